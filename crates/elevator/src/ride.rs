//! One ride from floor A to floor B over a [`Link`], as the digest's robot sequence (§7)
//! has it, for tools and tests (`storey elevator call`): read the config and actions, look
//! up the areas by floor name, subscribe, call, hold the doors while "boarding" and
//! "exiting", and record every state change with its bank time. The robot's elevator task
//! does the same through [`Link::poll`] from its step; this helper waits.

use crate::client::{Event, LiftEvent, Link, Request};
use crate::error::{Error, Result};
use crate::message::{Directory, SUBSCRIPTION_S};
use crate::protocol::parse_iso8601;
use serde::Serialize;
use serde_json::Value;
use std::time::{Duration, Instant};

/// How the ride behaves.
#[derive(Clone, Debug)]
pub struct RideOptions {
    /// Bank seconds the doors are held at A for boarding and at B for leaving.
    pub hold_s: f64,
    /// Real seconds the whole ride may take.
    pub timeout_s: f64,
}

impl Default for RideOptions {
    fn default() -> Self {
        RideOptions { hold_s: 3.0, timeout_s: 600.0 }
    }
}

/// One recorded change.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RideEvent {
    /// Bank seconds since the call was accepted.
    pub t_s: f64,
    /// The topic (`call_state/…`, `lift_N/doors`, …) or a link event (`link/…`).
    pub topic: String,
    /// The new state.
    pub state: String,
}

/// How the ride went.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RideReport {
    /// The call's `session_id` (0 if the call was refused).
    pub session_id: u64,
    /// The call reached `served`.
    pub served: bool,
    /// Why not, when not.
    pub reason: Option<String>,
    /// Every change, in order.
    pub events: Vec<RideEvent>,
}

/// Landing areas by floor name, deck areas by lift id, and ids to call with.
struct Ids {
    from: u64,
    to: u64,
    decks: Vec<(u64, u64)>,
    terminal: u64,
    action: u64,
}

fn wait_reply(link: &Link, id: u64, deadline: Instant, want: Option<&str>, seen: &mut Vec<Event>) -> Result<Value> {
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let Some(e) = link.wait(left.max(Duration::from_millis(1))) else {
            return Err(Error::Protocol(format!("no reply to request {id}")));
        };
        match e {
            Event::Reply { request_id, call_type, data, .. } if request_id == id => {
                if want.is_none() || call_type.as_deref() == want {
                    return Ok(data);
                }
            }
            Event::Refused { request_id, status, message } if request_id == id => {
                return Err(Error::Http { what: "elevator request", status, message });
            }
            Event::Timeout { request_id } if request_id == id => {
                return Err(Error::Protocol(format!("request {id} timed out")));
            }
            Event::Failed { reason } => return Err(Error::Protocol(reason)),
            other => seen.push(other),
        }
        if Instant::now() >= deadline {
            return Err(Error::Protocol(format!("no reply to request {id}")));
        }
    }
}

fn ids(config: &Value, actions: &Value, from: &str, to: &str) -> Result<Ids> {
    let dir = Directory::read(config, actions).map_err(Error::Protocol)?;
    let area = |name: &str| -> Result<u64> {
        dir.area(name).ok_or_else(|| Error::Config {
            field: "floor".into(),
            message: format!("the bank has no floor named `{name}`"),
        })
    };
    let group = dir.groups.first().ok_or_else(|| Error::Protocol("config lists no group".into()))?;
    let decks = group.lifts.iter().map(|l| (l.lift_id, l.deck)).collect();
    Ok(Ids { from: area(from)?, to: area(to)?, decks, terminal: group.terminal, action: dir.action })
}

/// Rides from floor `from` to floor `to` (the building's level names); `on` sees every
/// recorded change as it happens.
pub fn ride(
    link: &Link,
    from: &str,
    to: &str,
    options: &RideOptions,
    mut on: impl FnMut(&RideEvent),
) -> Result<RideReport> {
    let deadline = Instant::now() + Duration::from_secs_f64(options.timeout_s);
    let mut early = Vec::new();
    let config = wait_reply(link, link.send(Request::Config)?, deadline, Some("config"), &mut early)?;
    let actions = wait_reply(link, link.send(Request::Actions)?, deadline, Some("actions"), &mut early)?;
    let ids = ids(&config, &actions, from, to)?;
    let topics = ["lift_+/position", "lift_+/doors", "lift_+/status", "lift_+/stopping", "call_state/+/+"];
    let sub = link.send(Request::Monitor {
        subtopics: topics.iter().map(|t| t.to_string()).collect(),
        duration_s: SUBSCRIPTION_S,
    })?;
    wait_reply(link, sub, deadline, None, &mut early)?;
    let call = Request::Call { area: ids.from, destination: ids.to, action: ids.action, terminal: ids.terminal };
    let accepted = wait_reply(link, link.send(call)?, deadline, Some("action"), &mut early)?;
    let sid = accepted["session_id"]
        .as_u64()
        .ok_or_else(|| Error::Protocol(format!("action result without session_id: {accepted}")))?;
    let t0 = accepted["time"].as_str().and_then(parse_iso8601);
    let mut report = RideReport { session_id: sid, served: false, reason: None, events: Vec::new() };
    let mut lift: Option<u64> = None;
    let mut deck: Option<u64> = None;
    let mut last_t = 0.0;
    let mut record = |report: &mut RideReport, time: Option<&str>, topic: String, state: String| {
        let t = match (time.and_then(parse_iso8601), t0) {
            (Some(t), Some(t0)) => t - t0,
            _ => last_t,
        };
        last_t = t;
        let e = RideEvent { t_s: (t * 1000.0).round() / 1000.0, topic, state };
        on(&e);
        report.events.push(e);
    };
    let mut queue: std::collections::VecDeque<Event> = early.into();
    loop {
        let e = match queue.pop_front() {
            Some(e) => e,
            None => {
                let left = deadline.saturating_duration_since(Instant::now());
                match link.wait(left.min(Duration::from_millis(250))) {
                    Some(e) => e,
                    None if Instant::now() >= deadline => {
                        report.reason = Some("timed out".into());
                        let _ = link.send(Request::Delete { session_id: sid });
                        return Ok(report);
                    }
                    None => continue,
                }
            }
        };
        match e {
            Event::CallState { session_id, state, lift_deck, cancel_reason, time, .. } if session_id == sid => {
                if let Some(d) = lift_deck {
                    deck = Some(d);
                    lift = ids.decks.iter().find(|x| x.1 == d).map(|x| x.0);
                }
                record(&mut report, Some(&time), format!("call_state/{sid}"), state.clone());
                // Hold the doors while "boarding" at A and "leaving" at B.
                let hold = |area: u64| {
                    if let Some(d) = deck {
                        let r =
                            Request::HoldOpen { lift_deck: d, served_area: area, hard_s: options.hold_s, soft_s: 0.0 };
                        let _ = link.send(r);
                    }
                };
                match state.as_str() {
                    "served" => {
                        hold(ids.to);
                        report.served = true;
                        return Ok(report);
                    }
                    "being_served" => hold(ids.from),
                    "cancelled" => {
                        report.reason =
                            Some(format!("cancelled: {}", cancel_reason.unwrap_or_else(|| "unknown".into())));
                        return Ok(report);
                    }
                    _ => {}
                }
            }
            Event::Lift { lift_id, event, time } if Some(lift_id) == lift => {
                let (topic, state) = match &event {
                    LiftEvent::Doors { landing, state } => {
                        (format!("lift_{lift_id}/doors"), format!("{state} at {landing}"))
                    }
                    LiftEvent::Position { cur, moving_state, dir } => {
                        (format!("lift_{lift_id}/position"), format!("{moving_state} {dir} at floor {cur}"))
                    }
                    LiftEvent::Status { fault_active, lift_mode } => {
                        (format!("lift_{lift_id}/status"), format!("fault_active={fault_active} lift_mode={lift_mode}"))
                    }
                    LiftEvent::Stopping { landing, inbound, outbound } => (
                        format!("lift_{lift_id}/stopping"),
                        format!("at {landing} inbound {inbound:?} outbound {outbound:?}"),
                    ),
                    LiftEvent::NextStop { next_stop, .. } => {
                        (format!("lift_{lift_id}/next_stop_eta"), format!("{next_stop:?}"))
                    }
                };
                record(&mut report, Some(&time), topic, state);
            }
            Event::Disconnected { reason } => record(&mut report, None, "link/disconnected".into(), reason),
            Event::Connected { resumed, .. } => {
                record(&mut report, None, "link/connected".into(), format!("resumed={resumed}"))
            }
            Event::TokenExpired => record(&mut report, None, "link/token".into(), "expired".into()),
            Event::Timeout { request_id } => {
                record(&mut report, None, "link/timeout".into(), format!("request {request_id}"))
            }
            Event::Failed { reason } => {
                report.reason = Some(format!("link failed: {reason}"));
                return Ok(report);
            }
            _ => {}
        }
    }
}
