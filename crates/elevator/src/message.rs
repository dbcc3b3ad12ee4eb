//! The elevator API's messages as typed values, with no transport: what a robot asks
//! ([`Request`]), what it hears ([`Event`]), the frame text of a request ([`encode`]) and
//! the event of a server frame ([`decode`]), and the bank's [`Directory`] read from the
//! `config` and `actions` replies. The socket client ([`crate::client::Link`]) and a robot
//! that is coupled to a [`crate::Service`] in the same process (a simulator's harness)
//! share them, so both speak the same frames.

use crate::protocol::{Incoming, iso8601, read_incoming};
use serde_json::{Value, json};

/// The longest subscription KONE allows (s): what a caller asks for and renews.
pub const SUBSCRIPTION_S: f64 = 300.0;
/// A subscription this short (s, KONE's least) ends the caller's interest in the topics.
pub const CUT_SHORT_S: f64 = 1.0;

/// What the robot asks of the bank.
#[derive(Clone, Debug, PartialEq)]
pub enum Request {
    /// `common-api` `config`.
    Config,
    /// `common-api` `actions`.
    Actions,
    /// `common-api` `ping`.
    Ping,
    /// A destination call from landing area `area` to `destination`.
    Call {
        /// Source landing area.
        area: u64,
        /// Destination landing area.
        destination: u64,
        /// Action id (from `actions`).
        action: u64,
        /// Terminal id (from `config`).
        terminal: u64,
    },
    /// Hold a car's doors at a landing.
    HoldOpen {
        /// Deck area of the car.
        lift_deck: u64,
        /// Landing area.
        served_area: u64,
        /// Seconds always held (0-10).
        hard_s: f64,
        /// Seconds held until someone passes (0-30).
        soft_s: f64,
    },
    /// Cancel a call.
    Delete {
        /// The call's `session_id`.
        session_id: u64,
    },
    /// Subscribe to the request's group for `duration_s` (the socket client renews a
    /// subscription until the link closes, unless it was cut short: a subscription of
    /// [`CUT_SHORT_S`] or less is how a caller leaves a group's topics).
    Monitor {
        /// Topics, `+` wildcards allowed.
        subtopics: Vec<String>,
        /// How long (s): KONE allows 1 to 300 ([`SUBSCRIPTION_S`]); sent as whole seconds,
        /// rounded up (at least 1).
        duration_s: f64,
    },
}

/// A lift topic's event, typed.
#[derive(Clone, Debug, PartialEq)]
pub enum LiftEvent {
    /// `lift_N/position`.
    Position {
        /// Group floor id it is at or passing.
        cur: u64,
        /// `moving_state`.
        moving_state: String,
        /// `dir`.
        dir: String,
    },
    /// `lift_N/doors`.
    Doors {
        /// Landing area.
        landing: u64,
        /// `state` (OPENING, OPENED, CLOSING, CLOSED, NUDGING, …).
        state: String,
    },
    /// `lift_N/status`.
    Status {
        /// A fault is active.
        fault_active: bool,
        /// `lift_mode` (-1: out of service).
        lift_mode: i64,
    },
    /// `lift_N/stopping`.
    Stopping {
        /// Landing the car brakes for.
        landing: u64,
        /// Calls boarding there.
        inbound: Vec<u64>,
        /// Calls leaving there.
        outbound: Vec<u64>,
    },
    /// `lift_N/next_stop_eta`.
    NextStop {
        /// Landing area of the next stop.
        next_stop: Option<u64>,
        /// When (ISO-8601).
        eta: Option<String>,
    },
}

/// What the link reports.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// A socket is open and a session held.
    Connected {
        /// The session (KONE `sessionId`).
        session_id: String,
        /// An earlier session was resumed.
        resumed: bool,
    },
    /// The socket closed or failed; the link reconnects.
    Disconnected {
        /// Why.
        reason: String,
    },
    /// The server said the token expired; the link fetches another.
    TokenExpired,
    /// A request was acknowledged (or its result arrived).
    Reply {
        /// The request id.
        request_id: u64,
        /// Status code.
        status: u16,
        /// `callType` of a result frame; `None` for the ack.
        call_type: Option<String>,
        /// Data.
        data: Value,
    },
    /// A request was refused.
    Refused {
        /// The id.
        request_id: u64,
        /// Status code (400, 401, 403, 404, 409).
        status: u16,
        /// The server's reason.
        message: String,
    },
    /// A request got no reply within the timeout.
    Timeout {
        /// The id.
        request_id: u64,
    },
    /// A call changed state.
    CallState {
        /// The call's `session_id`.
        session_id: u64,
        /// `being_allocated`, `fixed`, `being_served`, `served_soon`, `served`, `cancelled`.
        state: String,
        /// The deck area serving it, once fixed.
        lift_deck: Option<u64>,
        /// ETA (ISO-8601) when given.
        eta: Option<String>,
        /// Why, when cancelled.
        cancel_reason: Option<String>,
        /// Its `time`.
        time: String,
    },
    /// A lift topic.
    Lift {
        /// `lift_id`.
        lift_id: u64,
        /// The event.
        event: LiftEvent,
        /// Its `time`.
        time: String,
    },
    /// The link gave up (credentials refused, too many failed attempts).
    Failed {
        /// Why.
        reason: String,
    },
}

/// The frame of request `r` with id `id` to group `group` of building `building_id`
/// (`building:…`); `unix_s` is the time stamped into calls.
pub fn encode(id: u64, r: &Request, building_id: &str, group: &str, unix_s: f64) -> String {
    let (b, g) = (building_id, group);
    let time = iso8601(unix_s);
    let common =
        |ct: &str| json!({ "type": "common-api", "requestId": id, "buildingId": b, "groupId": g, "callType": ct });
    let call = |ct: &str, payload: Value| json!({ "type": "lift-call-api-v2", "requestId": id, "buildingId": b, "groupId": g, "callType": ct, "payload": payload });
    let v = match r {
        Request::Config => common("config"),
        Request::Actions => common("actions"),
        Request::Ping => common("ping"),
        Request::Call { area, destination, action, terminal } => call(
            "action",
            json!({ "request_id": id, "area": area, "time": time, "terminal": terminal,
                "call": { "action": action, "destination": destination } }),
        ),
        Request::HoldOpen { lift_deck, served_area, hard_s, soft_s } => call(
            "hold_open",
            json!({ "request_id": id, "time": time, "lift_deck": lift_deck, "served_area": served_area,
                "hard_time": hard_s, "soft_time": soft_s }),
        ),
        Request::Delete { session_id } => call("delete", json!({ "request_id": id, "session_id": session_id })),
        Request::Monitor { subtopics, duration_s } => json!({
            "type": "site-monitoring", "requestId": id, "buildingId": b, "groupId": g, "callType": "monitor",
            "payload": { "sub": "storey", "duration": duration_s.ceil().max(1.0) as u64, "subtopics": subtopics },
        }),
    };
    v.to_string()
}

/// The event a server frame carries for a client that keeps no state: a reply (an ack
/// with `call_type: None`, a result with its `callType`), a refusal, or a monitoring
/// event; `None` for a frame that is none of these (a client ignores what it does not
/// know) or whose request id is not a number.
pub fn decode(frame: &str) -> Option<Event> {
    match read_incoming(frame)? {
        Incoming::Reply { request_id, status, message, data } => {
            let request_id = request_id.parse().ok()?;
            Some(if status >= 300 {
                Event::Refused { request_id, status, message: message.unwrap_or_default() }
            } else {
                Event::Reply { request_id, status, call_type: None, data }
            })
        }
        Incoming::Result { call_type, request_id, data } => {
            Some(Event::Reply { request_id: request_id.parse().ok()?, status: 201, call_type: Some(call_type), data })
        }
        Incoming::Event { subtopic, data } => typed_event(&subtopic, &data),
    }
}

/// One car as the bank's `config` lists it.
#[derive(Clone, Debug, PartialEq)]
pub struct LiftEntry {
    /// `lift_id` (the `lift_N` of event topics).
    pub lift_id: u64,
    /// `lift_name` (the car's name in the building, e.g. `A1`).
    pub name: String,
    /// Its deck's area id (`allocated_lift_deck`, `lift_deck` of a hold).
    pub deck: u64,
}

/// One group (a bank of cars with one dispatcher).
#[derive(Clone, Debug, PartialEq)]
pub struct GroupEntry {
    /// `group_id`.
    pub id: String,
    /// Its name (the bank's name).
    pub name: String,
    /// Its cars.
    pub lifts: Vec<LiftEntry>,
    /// Its first terminal (calls are given from it).
    pub terminal: u64,
}

/// What a caller needs to know of a bank, read from its `config` and `actions` replies.
#[derive(Clone, Debug, PartialEq)]
pub struct Directory {
    /// Landing areas by floor short name.
    pub areas: Vec<(String, u64)>,
    /// Groups.
    pub groups: Vec<GroupEntry>,
    /// The enabled destination-call action id.
    pub action: u64,
}

impl Directory {
    /// Reads the `config` and `actions` data; the error names what is missing.
    pub fn read(config: &Value, actions: &Value) -> Result<Directory, String> {
        let areas: Vec<(String, u64)> = config["destinations"]
            .as_array()
            .ok_or("config has no `destinations` array")?
            .iter()
            .filter_map(|d| Some((d["short_name"].as_str()?.to_string(), d["area_id"].as_u64()?)))
            .collect();
        let mut groups = Vec::new();
        for (i, g) in config["groups"].as_array().ok_or("config has no `groups` array")?.iter().enumerate() {
            let id = g["group_id"].as_str().ok_or(format!("config groups[{i}] has no group_id"))?.to_string();
            let lifts = g["lifts"]
                .as_array()
                .map(|l| {
                    l.iter()
                        .filter_map(|x| {
                            Some(LiftEntry {
                                lift_id: x["lift_id"].as_u64()?,
                                name: x["lift_name"].as_str().unwrap_or_default().to_string(),
                                deck: x["decks"][0]["area_id"].as_u64()?,
                            })
                        })
                        .collect()
                })
                .unwrap_or_default();
            let terminal = g["terminals"][0].as_u64().ok_or(format!("config groups[{i}] lists no terminal"))?;
            let name = g["name"].as_str().unwrap_or_default().to_string();
            groups.push(GroupEntry { id, name, lifts, terminal });
        }
        let action = actions["call_types"]
            .as_array()
            .and_then(|a| a.iter().find(|x| x["action_type"] == "destination" && x["disabled"] != true))
            .and_then(|x| x["action_id"].as_u64())
            .ok_or("actions lists no enabled destination call")?;
        Ok(Directory { areas, groups, action })
    }

    /// The landing area of the floor named `floor`.
    pub fn area(&self, floor: &str) -> Option<u64> {
        self.areas.iter().find(|(n, _)| n == floor).map(|a| a.1)
    }

    /// The floor name of landing area `area`.
    pub fn floor_of(&self, area: u64) -> Option<&str> {
        self.areas.iter().find(|a| a.1 == area).map(|a| a.0.as_str())
    }

    /// The group named `name` (a bank's name).
    pub fn group(&self, name: &str) -> Option<&GroupEntry> {
        self.groups.iter().find(|g| g.name == name)
    }

    /// The car whose deck area is `deck`.
    pub fn lift_of_deck(&self, deck: u64) -> Option<&LiftEntry> {
        self.groups.iter().flat_map(|g| &g.lifts).find(|l| l.deck == deck)
    }
}

/// A monitoring frame as a typed event.
pub(crate) fn typed_event(subtopic: &str, d: &Value) -> Option<Event> {
    let mut parts = subtopic.split('/');
    let head = parts.next()?;
    let time = d["time"].as_str().unwrap_or_default().to_string();
    if head == "call_state" {
        let session_id = parts.next()?.parse().ok()?;
        let state = parts.next()?.to_string();
        return Some(Event::CallState {
            session_id,
            state,
            lift_deck: d["allocated_lift_deck"].get(0).and_then(Value::as_u64),
            eta: d["eta"].as_str().map(str::to_string),
            cancel_reason: d["cancel_reason"].as_str().map(str::to_string),
            time,
        });
    }
    let lift_id = head.strip_prefix("lift_")?.parse().ok()?;
    let s = |v: &Value| v.as_str().unwrap_or_default().to_string();
    let ids = |v: &Value| v.as_array().map(|a| a.iter().filter_map(Value::as_u64).collect()).unwrap_or_default();
    let event = match parts.next()? {
        "position" => {
            LiftEvent::Position { cur: d["cur"].as_u64()?, moving_state: s(&d["moving_state"]), dir: s(&d["dir"]) }
        }
        "doors" => LiftEvent::Doors { landing: d["landing"].as_u64()?, state: s(&d["state"]) },
        "status" => LiftEvent::Status {
            fault_active: d["fault_active"].as_bool()?,
            lift_mode: d["lift_mode"].as_i64().unwrap_or(0),
        },
        "stopping" => {
            let door = &d["decks"]["doors"][0];
            LiftEvent::Stopping {
                landing: door["landing"].as_u64()?,
                inbound: ids(&door["inbound"]),
                outbound: ids(&door["outbound"]),
            }
        }
        "next_stop_eta" => LiftEvent::NextStop {
            next_stop: d["decks"]["next_stop"].as_u64(),
            eta: d["eta"].as_str().map(str::to_string),
        },
        _ => return None,
    };
    Some(Event::Lift { lift_id, event, time })
}
