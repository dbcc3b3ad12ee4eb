//! The control center's domain (seed paper IV.D.3): recipients, parcels and their states,
//! robots, tours. A parcel's life is
//! `received → loaded → en_route → arrived → delivered | absent → returned`;
//! [`ParcelState::can_become`] is the one rule every store applies before it writes.

use serde::{Deserialize, Serialize};

/// Where a parcel is in its life.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ParcelState {
    /// At the station (a drone brought it).
    Received,
    /// In a robot's box, on a tour.
    Loaded,
    /// The robot left the station with it.
    EnRoute,
    /// The robot is at the recipient's door.
    Arrived,
    /// Handed over.
    Delivered,
    /// The recipient did not come (or said "not here").
    Absent,
    /// Back at the station after an absence or a cancel.
    Returned,
    /// Cancelled by the operator before it left.
    Cancelled,
}

impl ParcelState {
    /// All states.
    pub const ALL: [ParcelState; 8] = [
        ParcelState::Received,
        ParcelState::Loaded,
        ParcelState::EnRoute,
        ParcelState::Arrived,
        ParcelState::Delivered,
        ParcelState::Absent,
        ParcelState::Returned,
        ParcelState::Cancelled,
    ];

    /// The name used in the database and on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            ParcelState::Received => "received",
            ParcelState::Loaded => "loaded",
            ParcelState::EnRoute => "en_route",
            ParcelState::Arrived => "arrived",
            ParcelState::Delivered => "delivered",
            ParcelState::Absent => "absent",
            ParcelState::Returned => "returned",
            ParcelState::Cancelled => "cancelled",
        }
    }

    /// The state named `s`.
    pub fn parse(s: &str) -> Option<ParcelState> {
        ParcelState::ALL.into_iter().find(|p| p.as_str() == s)
    }

    /// Whether a parcel in this state may become `to`.
    pub fn can_become(self, to: ParcelState) -> bool {
        use ParcelState::*;
        matches!(
            (self, to),
            (Received, Loaded)
                | (Received, Cancelled)
                | (Loaded, EnRoute)
                | (Loaded, Received)
                | (Loaded, Cancelled)
                | (EnRoute, Arrived)
                | (EnRoute, Returned)
                | (Arrived, Delivered)
                | (Arrived, Absent)
                | (Absent, Returned)
        )
    }

    /// No further change is possible.
    pub fn is_final(self) -> bool {
        ParcelState::ALL.iter().all(|&t| !self.can_become(t))
    }
}

/// A recipient.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Recipient {
    /// Id.
    pub id: i64,
    /// Name.
    pub name: String,
    /// Room number (looked up in the building's map).
    pub room: String,
    /// How to reach them (a phone number or address the notifier understands).
    pub contact: String,
}

/// A parcel.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Parcel {
    /// Id (the operator's label).
    pub id: String,
    /// Its recipient.
    pub recipient: i64,
    /// State.
    pub state: ParcelState,
    /// The tour carrying it.
    pub tour: Option<i64>,
    /// Last change (s since 1970).
    pub updated_s: f64,
}

/// A robot as the center knows it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct RobotRecord {
    /// Id.
    pub id: String,
    /// What it last said it does (`idle`, `touring`, …).
    pub state: String,
    /// Floor it last reported.
    pub floor: Option<String>,
    /// Pose it last reported (x, y, yaw in the floor's map frame).
    pub pose: Option<[f64; 3]>,
    /// Battery (0-1).
    pub battery: Option<f64>,
    /// When it was last heard from (s since 1970).
    pub seen_s: Option<f64>,
}

/// A tour: the parcels one robot carries, in delivery order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Tour {
    /// Id.
    pub id: i64,
    /// The robot.
    pub robot: String,
    /// `open` while parcels are out, `done` after.
    pub state: String,
    /// Parcel ids in order.
    pub parcels: Vec<String>,
}

/// One audit-log line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct AuditEntry {
    /// Sequence.
    pub id: i64,
    /// When (s since 1970).
    pub t_s: f64,
    /// `parcel`, `robot`, `tour`, `recipient`, `outbox`.
    pub entity: String,
    /// Its id.
    pub entity_id: String,
    /// Old state (empty on creation).
    pub from: String,
    /// New state.
    pub to: String,
    /// Why (`robot r1 seq 7`, `operator`, `recipient link`, `absent timeout`).
    pub cause: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_delivered_parcel_never_moves_and_every_path_ends() {
        use ParcelState::*;
        assert!(Delivered.is_final() && Returned.is_final() && Cancelled.is_final());
        assert!(!Delivered.can_become(EnRoute));
        assert!(!Arrived.can_become(Returned));
        // Every state reaches a final state.
        for s in ParcelState::ALL {
            let mut frontier = vec![s];
            let mut seen = vec![s];
            while let Some(x) = frontier.pop() {
                for t in ParcelState::ALL {
                    if x.can_become(t) && !seen.contains(&t) {
                        seen.push(t);
                        frontier.push(t);
                    }
                }
            }
            assert!(seen.iter().any(|x| x.is_final()), "{s:?}");
            assert_eq!(ParcelState::parse(s.as_str()), Some(s));
        }
    }
}
