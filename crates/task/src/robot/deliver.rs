//! Delivering parcels with the control center (seed paper IV.D.3).
//!
//! The robot talks to the center through its link ([`storey_center::link::RobotLink`]:
//! numbered messages kept until acknowledged, resent on every new connection). The
//! transport (a WebSocket client, or a harness that carries frames to a center in the same
//! process) says [`CenterEvent::Connected`] / [`CenterEvent::Disconnected`], hands in the
//! center's frames, and sends [`crate::Output::center`].
//!
//! A tour: docked and loaded, the robot reports its **departure** (it does not leave
//! before the center answers with the **tour**: parcels, rooms, in the order the center
//! planned); it drives to each stop's room, reports its **arrival** and waits
//! ([`DeliveryPhase::AtDoor`]); the center answers **open the box** (the recipient is at the
//! door: the robot asks its box to open, [`BoxRequest::Open`], and reports the parcel
//! **delivered** when the box says it was taken) or **recipient absent** (the parcel stays
//! aboard); after the last stop it returns to the station it left, docks by the markers and
//! reports the parcels it brought back **returned**. A stop whose room the robot's map does
//! not have is skipped and its parcel returned.

use super::Robot;
use crate::frame::{BoxEvent, CenterEvent, InEvent};
use crate::output::{BoxRequest, Request, RobotEvent};
use crate::state::{DeliveryPhase, DockPhase, Reason, TaskState};
use storey_center::link::{CenterMsg, RobotLink, RobotMsg, Stop};

/// Seconds between two position reports to the center (while connected).
pub const HEARTBEAT_S: f64 = 5.0;

/// The robot's side of the center link.
pub(super) struct CenterLink {
    link: RobotLink,
    connected: bool,
    /// Frames for this step's output.
    out: Vec<String>,
    last_heartbeat: Option<f64>,
    /// The box was asked to open for the parcel at the door.
    box_asked: bool,
}

/// The tour being delivered, as the robot knows it.
#[derive(Clone, Debug, PartialEq)]
pub struct Tour {
    /// The center's tour id.
    pub id: i64,
    /// The stops in the center's order.
    pub stops: Vec<Stop>,
    /// Index of the stop driven to or served (`stops.len()`: returning).
    pub next: usize,
    /// Parcels handed over.
    pub delivered: Vec<String>,
    /// Parcels aboard whose recipient was absent (or whose room was not found).
    pub kept: Vec<String>,
    /// The station the tour started from and returns to (a goal of [`Robot::go_to`]).
    pub station: String,
}

/// What the robot's tours came to so far (the robot's own count; the center's database
/// is the record).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Deliveries {
    /// Tours finished (back at the station).
    pub tours: usize,
    /// Parcels delivered.
    pub delivered: usize,
    /// Parcels brought back and reported returned.
    pub returned: usize,
}

impl Robot {
    /// Talks to a control center as robot `robot` with `token`: from now on a loaded robot
    /// reports its departure and delivers the tour it is given (see the module's doc).
    /// Frames go out in [`crate::Output::center`] while the transport says it is connected.
    pub fn connect_center(&mut self, robot: &str, token: &str) {
        self.center = Some(CenterLink {
            link: RobotLink::new(robot, token),
            connected: false,
            out: Vec::new(),
            last_heartbeat: None,
            box_asked: false,
        });
    }

    /// The tour in progress.
    pub fn tour(&self) -> Option<&Tour> {
        self.tour.as_ref()
    }

    /// What the tours came to so far.
    pub fn deliveries(&self) -> &Deliveries {
        &self.deliveries
    }

    /// Messages to the center not yet acknowledged.
    pub fn center_pending(&self) -> usize {
        self.center.as_ref().map_or(0, |c| c.link.pending())
    }

    /// Numbers and sends a message (sent on the next connection when not connected now).
    fn tell(&mut self, msg: RobotMsg) {
        if let Some(c) = self.center.as_mut() {
            let f = c.link.send(msg);
            if c.connected {
                c.out.push(f);
            }
        }
    }

    /// The frames for this step's output.
    pub(super) fn center_frames(&mut self) -> Vec<String> {
        self.center.as_mut().map(|c| std::mem::take(&mut c.out)).unwrap_or_default()
    }

    /// Loaded at the station: report the departure (the tour comes back).
    pub(super) fn report_departure(&mut self) {
        self.tell(RobotMsg::Departure);
    }

    pub(super) fn on_center(&mut self, e: &CenterEvent) {
        let Some(c) = self.center.as_mut() else {
            self.events.push(RobotEvent::Unexpected(InEvent::Center(e.clone())));
            return;
        };
        match e {
            CenterEvent::Connected => {
                c.connected = true;
                c.out.extend(c.link.connect());
            }
            CenterEvent::Disconnected => c.connected = false,
            CenterEvent::Frame(f) => match c.link.receive(f) {
                Some(m) => self.on_center_msg(m),
                None => self.events.push(RobotEvent::Unexpected(InEvent::Center(e.clone()))),
            },
        }
    }

    fn on_center_msg(&mut self, m: CenterMsg) {
        match m {
            CenterMsg::Welcome { .. } | CenterMsg::Ack { .. } => {}
            CenterMsg::Refused { seq, status, message } => {
                tracing::warn!(seq, status, %message, "the center refused a message");
            }
            CenterMsg::Tour { tour, stops } => {
                // A tour already known (resent after a reconnect) changes nothing.
                if self.tour.as_ref().is_some_and(|t| t.id == tour) || stops.is_empty() {
                    return;
                }
                let station = self.station_goal();
                tracing::info!(tour, stops = stops.len(), %station, "tour received");
                self.tour = Some(Tour { id: tour, stops, next: 0, delivered: Vec::new(), kept: Vec::new(), station });
                self.drive_to_stop();
            }
            CenterMsg::OpenBox { parcel } => {
                if self.at_door(&parcel, DeliveryPhase::AtDoor) {
                    if let Some(c) = self.center.as_mut() {
                        c.box_asked = false;
                    }
                    self.transition(
                        TaskState::Delivering { parcel, phase: DeliveryPhase::BoxOpen },
                        Reason::RecipientHere,
                    );
                }
            }
            CenterMsg::RecipientAbsent { parcel } => {
                if self.at_door(&parcel, DeliveryPhase::AtDoor) {
                    if let Some(t) = self.tour.as_mut() {
                        t.kept.push(parcel);
                    }
                    self.next_stop(Reason::RecipientAbsent);
                }
            }
        }
    }

    pub(super) fn on_box(&mut self, e: &BoxEvent) {
        let BoxEvent::Taken { parcel } = e;
        if !self.at_door(parcel, DeliveryPhase::BoxOpen) {
            self.events.push(RobotEvent::Unexpected(InEvent::ParcelBox(e.clone())));
            return;
        }
        self.tell(RobotMsg::Delivered { parcel: parcel.clone() });
        if let Some(t) = self.tour.as_mut() {
            t.delivered.push(parcel.clone());
        }
        self.deliveries.delivered += 1;
        self.next_stop(Reason::ParcelTaken);
    }

    fn at_door(&self, parcel: &str, phase: DeliveryPhase) -> bool {
        matches!(&self.state, TaskState::Delivering { parcel: p, phase: q } if p == parcel && *q == phase)
    }

    /// The goal that brings the robot back to the station it stands in (or the map's).
    fn station_goal(&self) -> String {
        let node = self.docking.as_ref().map(|d| d.node).and_then(|n| self.graph.nodes.get(n));
        match node.and_then(|n| self.graph.floors.get(n.floor.0 as usize).map(|f| (f, n))) {
            Some((f, n)) => format!("{}:{}", f.name, n.id),
            None => "dock".to_owned(),
        }
    }

    /// Drives to the current stop's room, or back to the station after the last; a room
    /// the map does not have is skipped (its parcel kept aboard).
    fn drive_to_stop(&mut self) {
        loop {
            let Some(t) = self.tour.as_ref() else { return };
            let goal = match t.stops.get(t.next) {
                Some(s) => s.room.clone(),
                None => t.station.clone(),
            };
            match self.go_to(&goal) {
                Ok(()) => return,
                Err(err) => {
                    tracing::warn!(%goal, %err, "a tour stop the map does not have: its parcel stays aboard");
                    let Some(t) = self.tour.as_mut() else { return };
                    match t.stops.get(t.next) {
                        Some(s) => {
                            let p = s.parcel.clone();
                            t.kept.push(p);
                            t.next += 1;
                        }
                        None => {
                            // No station to return to: the tour ends where the robot is.
                            self.end_tour();
                            return;
                        }
                    }
                }
            }
        }
    }

    /// On to the next stop: at the same door at once, else driving there.
    fn next_stop(&mut self, reason: Reason) {
        let Some(t) = self.tour.as_mut() else { return };
        let here = t.stops.get(t.next).map(|s| s.room.clone());
        t.next += 1;
        let same = t.stops.get(t.next).is_some_and(|s| Some(&s.room) == here.as_ref());
        self.transition(TaskState::Idle, reason);
        if same {
            self.arrive_at_stop();
        } else {
            self.drive_to_stop();
        }
    }

    /// At the current stop's door: report the arrival and wait for the center.
    fn arrive_at_stop(&mut self) {
        let Some(parcel) = self.tour.as_ref().and_then(|t| t.stops.get(t.next)).map(|s| s.parcel.clone()) else {
            return;
        };
        self.tell(RobotMsg::Arrived { parcel: parcel.clone() });
        self.transition(TaskState::Delivering { parcel, phase: DeliveryPhase::AtDoor }, Reason::AtDoor);
    }

    /// Back at the station: the parcels brought back are returned, the tour is over.
    fn end_tour(&mut self) {
        let Some(t) = self.tour.take() else { return };
        let unvisited = t.stops.iter().skip(t.next).map(|s| s.parcel.clone());
        let back: Vec<String> = t.kept.iter().cloned().chain(unvisited).collect();
        for p in &back {
            self.tell(RobotMsg::Returned { parcel: p.clone() });
        }
        self.deliveries.tours += 1;
        self.deliveries.returned += back.len();
        tracing::info!(tour = t.id, delivered = t.delivered.len(), returned = back.len(), "tour done");
    }

    /// The tour's part of a step (after the drive): arrival at a stop, the box, the return,
    /// the position report.
    pub(super) fn deliver_step(&mut self, now: f64, requests: &mut Vec<Request>) {
        if self.center.is_none() {
            return;
        }
        // Read without cloning the state (this runs every step).
        let next_room = self.tour.as_ref().and_then(|t| t.stops.get(t.next)).map(|s| s.room.as_str());
        let at_stop = matches!(&self.state, TaskState::Arrived { goal } if next_room == Some(goal.as_str()));
        let open_box = match &self.state {
            TaskState::Delivering { parcel, phase: DeliveryPhase::BoxOpen }
                if self.center.as_ref().is_some_and(|c| !c.box_asked) =>
            {
                Some(parcel.clone())
            }
            _ => None,
        };
        let tour_done = matches!(self.state, TaskState::Docking { phase: DockPhase::Loading, .. })
            && self.tour.as_ref().is_some_and(|t| t.next >= t.stops.len());
        if at_stop {
            self.arrive_at_stop();
        } else if let Some(parcel) = open_box {
            if let Some(c) = self.center.as_mut() {
                c.box_asked = true;
            }
            requests.push(Request::ParcelBox(BoxRequest::Open { parcel }));
        } else if tour_done {
            self.end_tour();
        }
        self.heartbeat(now);
    }

    fn heartbeat(&mut self, now: f64) {
        let due = self
            .center
            .as_ref()
            .is_some_and(|c| c.connected && c.last_heartbeat.is_none_or(|t| now - t >= HEARTBEAT_S));
        let Some(p) = self.pose_at(now).filter(|_| due) else { return };
        let floor = self.graph.floors.get(p.floor.0 as usize).map_or(String::new(), |f| f.name.clone());
        let state = match self.state {
            TaskState::Driving { .. } | TaskState::Arrived { .. } => "driving",
            TaskState::Elevator { .. } => "riding",
            TaskState::Delivering { .. } => "delivering",
            TaskState::Docking { .. } => "docking",
            TaskState::Blocked { .. } => "blocked",
            TaskState::Lost => "lost",
            TaskState::Idle => "idle",
        };
        if let Some(c) = self.center.as_mut() {
            c.last_heartbeat = Some(now);
        }
        let [x, y, yaw] = p.pose;
        self.tell(RobotMsg::Position { floor, x, y, yaw, battery: None, state: state.into() });
    }
}
