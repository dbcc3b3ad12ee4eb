//! The robot ⇄ control-center link: JSON messages over a WebSocket (`/robot`), each robot
//! message with the robot's id and a sequence number. The center acknowledges a message
//! after its effect is committed and recognises a resent one by its number (acknowledged
//! again, applied once). [`RobotLink`] is the robot's side without transport: frames out,
//! frames in, unacknowledged messages kept for the next connection. It builds without the
//! server and database (`default-features = false`).

use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// What a robot says.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum RobotMsg {
    /// First on every connection: who it is.
    Hello {
        /// Its token.
        token: String,
    },
    /// It leaves the station: give it a tour (the center loads the waiting parcels).
    Departure,
    /// It is at a parcel's destination.
    Arrived {
        /// Parcel.
        parcel: String,
    },
    /// The recipient took the parcel.
    Delivered {
        /// Parcel.
        parcel: String,
    },
    /// The parcel is back at the station.
    Returned {
        /// Parcel.
        parcel: String,
    },
    /// Where it is (a heartbeat).
    Position {
        /// Floor name.
        floor: String,
        /// x (m, floor map frame).
        x: f64,
        /// y (m).
        y: f64,
        /// Heading (rad).
        yaw: f64,
        /// Battery 0-1.
        battery: Option<f64>,
        /// What it does (`driving`, `riding`, `delivering`, `docking`, `idle`).
        state: String,
    },
}

/// A robot message with its envelope.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    /// Robot id.
    pub robot: String,
    /// Sequence number (1, 2, …; `hello` carries 0).
    pub seq: u64,
    /// The message.
    #[serde(flatten)]
    pub msg: RobotMsg,
}

/// One stop of a tour.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stop {
    /// Parcel.
    pub parcel: String,
    /// Room number.
    pub room: String,
    /// Recipient's name.
    pub recipient: String,
}

/// What the center says.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum CenterMsg {
    /// The reply to `hello`: the last sequence number applied (continue above it).
    Welcome {
        /// Last applied.
        last_seq: u64,
    },
    /// A message's effect is committed (`duplicate`: it had been before).
    Ack {
        /// Its number.
        seq: u64,
        /// It was a resend.
        duplicate: bool,
    },
    /// A message was refused (not applied; do not resend).
    Refused {
        /// Its number.
        seq: u64,
        /// HTTP-style status.
        status: u16,
        /// Why.
        message: String,
    },
    /// The tour to drive, in order.
    Tour {
        /// Tour id.
        tour: i64,
        /// Stops in order.
        stops: Vec<Stop>,
    },
    /// The recipient is at the door: open the parcel box.
    OpenBox {
        /// Parcel.
        parcel: String,
    },
    /// The recipient is absent: move on (the parcel goes back).
    RecipientAbsent {
        /// Parcel.
        parcel: String,
    },
}

/// The robot's side of the link, without transport.
#[derive(Clone, Debug)]
pub struct RobotLink {
    robot: String,
    token: String,
    next: u64,
    unacked: VecDeque<(u64, String)>,
}

impl RobotLink {
    /// A link for robot `robot` with its token.
    pub fn new(robot: &str, token: &str) -> RobotLink {
        RobotLink { robot: robot.into(), token: token.into(), next: 1, unacked: VecDeque::new() }
    }

    fn frame(&self, seq: u64, msg: RobotMsg) -> String {
        // A robot message always serialises (plain strings and numbers).
        serde_json::to_string(&Envelope { robot: self.robot.clone(), seq, msg }).unwrap_or_default()
    }

    /// The frames to send on a new connection: `hello`, then every unacknowledged message.
    pub fn connect(&self) -> Vec<String> {
        let mut out = vec![self.frame(0, RobotMsg::Hello { token: self.token.clone() })];
        out.extend(self.unacked.iter().map(|(_, f)| f.clone()));
        out
    }

    /// Numbers and frames a message (kept until acknowledged).
    pub fn send(&mut self, msg: RobotMsg) -> String {
        let seq = self.next;
        self.next += 1;
        let f = self.frame(seq, msg);
        self.unacked.push_back((seq, f.clone()));
        f
    }

    /// Reads a center frame; acknowledgements clear what they acknowledge.
    pub fn receive(&mut self, frame: &str) -> Option<CenterMsg> {
        let m: CenterMsg = serde_json::from_str(frame).ok()?;
        match &m {
            CenterMsg::Ack { seq, .. } | CenterMsg::Refused { seq, .. } => self.unacked.retain(|(s, _)| s != seq),
            // Continue above what the center applied (a restarted robot starts over at 1).
            // (Numbers at or below `last_seq` that this link never sent mean the robot
            // restarted: what it holds unacknowledged was never applied.)
            CenterMsg::Welcome { last_seq } if *last_seq >= self.next => {
                let first = self.unacked.front().map_or(self.next, |(s, _)| *s);
                let shift = last_seq + 1 - first;
                self.next += shift;
                let robot = self.robot.clone();
                for (s, f) in self.unacked.iter_mut() {
                    *s += shift;
                    if let Ok(mut e) = serde_json::from_str::<Envelope>(f) {
                        e.seq = *s;
                        e.robot = robot.clone();
                        *f = serde_json::to_string(&e).unwrap_or_default();
                    }
                }
            }
            _ => {}
        }
        Some(m)
    }

    /// Messages not yet acknowledged.
    pub fn pending(&self) -> usize {
        self.unacked.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_round_trip_and_acks_clear_them() {
        let mut l = RobotLink::new("r1", "tok");
        let f = l.send(RobotMsg::Arrived { parcel: "P1".into() });
        assert_eq!(f, r#"{"robot":"r1","seq":1,"type":"arrived","parcel":"P1"}"#);
        let e: Envelope = serde_json::from_str(&f).unwrap();
        assert_eq!(e.msg, RobotMsg::Arrived { parcel: "P1".into() });
        l.send(RobotMsg::Departure);
        assert_eq!(l.connect().len(), 3);
        l.receive(r#"{"type":"ack","seq":1,"duplicate":false}"#);
        assert_eq!(l.pending(), 1);
        // A restarted robot learns where to continue.
        let mut fresh = RobotLink::new("r1", "tok");
        fresh.send(RobotMsg::Departure);
        fresh.receive(r#"{"type":"welcome","last_seq":7}"#);
        assert!(fresh.connect()[1].contains("\"seq\":8"), "{:?}", fresh.connect());
        assert!(serde_json::from_str::<Envelope>(r#"{"robot":"r","seq":1,"type":"fly"}"#).is_err());
    }
}
