//! Destination dispatch: which waiting call gets a car and which car (the least ETA among
//! those that serve both floors and have room), the queue of calls that found every car
//! full, and each call's progress from `fixed` to `served` as its car moves.

use super::{Call, Phase, Service};
use crate::bank::{Bank, DoorState, Motion};
use crate::protocol;
use serde_json::json;
use std::collections::BTreeMap;

impl<B: Bank> Service<B> {
    pub(super) fn dispatch(&mut self, now: f64) {
        let ids = self.fair_order();
        for id in ids {
            let Some(c) = self.calls.get(&id).cloned() else { continue };
            match c.phase {
                Phase::Allocating if now >= c.register_at => {
                    if std::mem::take(&mut self.cancel_next) {
                        self.cancel(id, "no_lifts_available");
                        continue;
                    }
                    match self.choose(&c) {
                        // No car has room now: the call waits its turn (calls are taken in
                        // arrival order), up to the queue's timeout.
                        Err(Unserved::Full) if now - c.register_at < self.site.options.queue_timeout_s => {}
                        Err(_) => self.cancel(id, "no_lifts_available"),
                        Ok((lift, eta)) => {
                            self.bank.stop_at(lift, c.from);
                            if let Some(x) = self.calls.get_mut(&id) {
                                x.lift = Some(lift);
                                x.phase = Phase::Fixed;
                            }
                            let eta = protocol::iso8601(self.epoch_unix_s + now + eta);
                            self.call_state(id, "fixed", json!({ "eta": eta }));
                        }
                    }
                }
                Phase::Fixed | Phase::Boarding | Phase::Riding | Phase::Arriving => {
                    let Some(lift) = c.lift else { continue };
                    let car = self.bank.car(lift);
                    let at = |k: usize| car.floor == Some(k) && car.door != DoorState::Closed;
                    let next = match c.phase {
                        Phase::Fixed if at(c.from) && car.door == DoorState::Opened => {
                            self.bank.stop_at(lift, c.to);
                            Some((Phase::Boarding, "being_served"))
                        }
                        Phase::Fixed if !at(c.from) && !car.stops.contains(&c.from) => {
                            self.cancel(id, "stop_skipped");
                            continue;
                        }
                        Phase::Boarding if car.floor != Some(c.from) => Some((Phase::Riding, "")),
                        Phase::Boarding if car.door == DoorState::Closed && !car.stops.contains(&c.to) => {
                            // A door that closed before the passenger's stop was registered
                            // (or a skip) gets it back.
                            self.bank.stop_at(lift, c.to);
                            None
                        }
                        Phase::Riding if car.next_stop == Some(c.to) && car.motion == Motion::Decelerating => {
                            Some((Phase::Arriving, "served_soon"))
                        }
                        Phase::Riding | Phase::Arriving if at(c.to) && car.door == DoorState::Opened => {
                            self.call_state(id, "served", json!({}));
                            self.calls.remove(&id);
                            continue;
                        }
                        Phase::Riding | Phase::Arriving if !at(c.to) && !car.stops.contains(&c.to) => {
                            self.cancel(id, "stop_skipped");
                            continue;
                        }
                        _ => None,
                    };
                    if let Some((p, state)) = next {
                        if let Some(x) = self.calls.get_mut(&id) {
                            x.phase = p;
                        }
                        if !state.is_empty() {
                            self.call_state(id, state, json!({}));
                        }
                    }
                }
                Phase::Allocating => {}
            }
        }
    }

    /// The calls in the order dispatch takes them: arrival order, except that a call still
    /// waiting for a car goes behind the waiting calls of principals (tokens) with fewer
    /// calls already given a car. One client's flood of calls then cannot keep another
    /// client's call waiting for more than a car's trip; with one principal (a harness)
    /// the order is arrival order.
    fn fair_order(&self) -> Vec<u64> {
        // A session's principal is its connection's (a detached session's calls count as one
        // principal's until it is resumed).
        let principal = |c: &Call| {
            let conn = self.sessions.get(&c.session).and_then(|s| s.conn).and_then(|k| self.conns.get(&k));
            conn.map_or("", |k| k.principal.as_str())
        };
        let mut served: BTreeMap<&str, usize> = BTreeMap::new();
        for c in self.calls.values() {
            *served.entry(principal(c)).or_default() += usize::from(c.phase != Phase::Allocating);
        }
        let waiting = |c: &Call| c.phase == Phase::Allocating;
        let least = self.calls.values().filter(|c| waiting(c)).map(|c| served[principal(c)]).min().unwrap_or(0);
        let mut ids: Vec<(usize, u64)> =
            self.calls.iter().map(|(&k, c)| (if waiting(c) { served[principal(c)] - least } else { 0 }, k)).collect();
        ids.sort_unstable();
        ids.into_iter().map(|(_, k)| k).collect()
    }

    /// Destination dispatch: the car of the call's group that serves both floors, is in
    /// service, has room for the group, and arrives first; or why there is none.
    fn choose(&self, c: &Call) -> Result<(usize, f64), Unserved> {
        let mut best: Option<(usize, f64)> = None;
        let mut full = false;
        for &lift in &self.site.groups[c.group] {
            let served = &self.site.served[lift];
            if !served.contains(&c.from) || !served.contains(&c.to) || self.lifts[lift].out_of_service {
                continue;
            }
            if !c.allowed.is_empty() && !c.allowed.contains(&lift) {
                continue;
            }
            let car = self.bank.car(lift);
            // Aboard now: the bank's load and the calls boarding or riding this car (calls
            // still waiting for it board later and do not fill it now).
            let boarding: u32 = self
                .calls
                .values()
                .filter(|x| {
                    x.lift == Some(lift) && matches!(x.phase, Phase::Boarding | Phase::Riding | Phase::Arriving)
                })
                .map(|x| x.size)
                .sum();
            let capacity = self.layout.lifts[lift].capacity;
            if car.load + boarding + c.size > capacity {
                // Room later, unless the group is larger than the car.
                full |= c.size <= capacity;
                continue;
            }
            let eta = self.bank.eta(lift, c.from);
            if best.is_none_or(|(_, e)| eta < e) {
                best = Some((lift, eta));
            }
        }
        best.ok_or(if full { Unserved::Full } else { Unserved::NoCar })
    }
}

/// Why a call got no car.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Unserved {
    /// A car would serve it but has no room now.
    Full,
    /// No car in service serves both floors (or none the call allows, or the group is
    /// larger than every car).
    NoCar,
}
