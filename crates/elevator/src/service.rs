//! The protocol's state machine over a [`Bank`], without transport: frames in, frames out.
//! The WebSocket server feeds it and so can a simulation harness (the same JSON, in a
//! fixed order, deterministic). It owns sessions, calls, subscriptions, door holds,
//! destination dispatch and the injected faults.
//!
//! Call states (our reading of KONE's, documented in `docs/elevator-api.md`):
//! `being_allocated` on receipt, `fixed` once a car is chosen (with its ETA to the source),
//! `being_served` when that car stands at the source with its doors open, `served_soon`
//! when it brakes for the destination, `served` when its doors open there; `cancelled`
//! (with `cancel_reason`) at any point before.

use crate::bank::{Bank, CarView, DoorState, Layout, Motion};
use crate::protocol::{self, CommonCall, Envelope, Refusal, Request, RequestId, event, reply, result};
use crate::site::{Site, SiteOptions};
use serde_json::{Value, json};
use std::collections::{BTreeMap, BTreeSet, VecDeque};

/// A fault the simulated bank injects on request.
#[derive(Clone, Debug, PartialEq)]
pub enum Fault {
    /// Every connection is dropped without a close frame.
    DropConnections,
    /// The next reply (ack and result) to any request is never sent.
    SwallowNextReply,
    /// The next destination call is cancelled with `no_lifts_available`.
    CancelNextCall,
    /// A car goes out of service (`lift_mode` -1, `fault_active`); its calls are
    /// cancelled with `cannot_serve_now`.
    OutOfService {
        /// The lift (index into the layout).
        lift: usize,
    },
    /// A car comes back into service.
    BackInService {
        /// The lift.
        lift: usize,
    },
    /// A person stands in the doorway of a car for `seconds` from the next time its doors
    /// open (at once if they are open).
    DoorHeld {
        /// The lift.
        lift: usize,
        /// How long (s).
        seconds: f64,
    },
    /// The car skips its next stop.
    SkipFloor {
        /// The lift.
        lift: usize,
    },
    /// Every token expires now (the server closes their sockets with 4401).
    ExpireTokens,
}

/// What the service asks its transport to do.
#[derive(Clone, Debug, PartialEq)]
pub enum Out {
    /// Send a text frame.
    Frame {
        /// Connection.
        conn: u64,
        /// The frame.
        text: String,
    },
    /// Send a close frame with a code and reason, then close.
    Close {
        /// Connection.
        conn: u64,
        /// WebSocket close code.
        code: u16,
        /// Reason.
        reason: String,
    },
    /// Drop the connection without a close frame (an injected fault).
    Drop {
        /// Connection.
        conn: u64,
    },
    /// Every token is expired now (an injected fault the transport applies).
    ExpireTokens,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    Allocating,
    Fixed,
    Boarding,
    Riding,
    Arriving,
}

#[derive(Clone, Debug)]
struct Call {
    session: String,
    group: usize,
    from: usize,
    to: usize,
    lift: Option<usize>,
    phase: Phase,
    register_at: f64,
    size: u32,
    allowed: Vec<usize>,
    /// The last state sent: (topic, data), for new subscribers.
    last: Option<(String, Value)>,
}

#[derive(Clone, Debug)]
struct Sub {
    pattern: String,
    until: f64,
}

#[derive(Clone, Debug, Default)]
struct Session {
    named: bool,
    conn: Option<u64>,
    subs: Vec<Sub>,
    detached_at: f64,
    /// Frames sent per request id (replayed when a resumed session repeats a request).
    replies: BTreeMap<String, Vec<String>>,
    /// Recent call-state frames (time, frame), for `resendLatestStateUpToSeconds`.
    log: VecDeque<(f64, String)>,
}

#[derive(Clone, Debug)]
struct Conn {
    session: String,
    scopes: Vec<String>,
    request_ids: BTreeSet<String>,
    generated: u64,
}

#[derive(Clone, Debug, Default)]
struct LiftState {
    last: Option<CarView>,
    out_of_service: bool,
    hard_until: f64,
    soft_until: f64,
    person_pending: f64,
    person_until: f64,
    open_since: Option<f64>,
    nudging: bool,
    held: bool,
}

/// Seconds a named session without a connection is kept.
const DETACHED_SESSION_S: f64 = 300.0;
/// Call-state frames kept per session for resends.
const LOG_FRAMES: usize = 64;

/// The protocol served over one bank.
pub struct Service<B: Bank> {
    bank: B,
    site: Site,
    layout: Layout,
    epoch_unix_s: f64,
    conns: BTreeMap<u64, Conn>,
    sessions: BTreeMap<String, Session>,
    calls: BTreeMap<u64, Call>,
    lifts: Vec<LiftState>,
    next: u64,
    swallow: bool,
    cancel_next: bool,
    schedule: Vec<(f64, Fault)>,
    out: Vec<Out>,
}

impl<B: Bank> Service<B> {
    /// A service over `bank`; event times are `epoch_unix_s` plus the bank's clock.
    pub fn new(bank: B, options: SiteOptions, epoch_unix_s: f64) -> Service<B> {
        let layout = bank.layout();
        let site = Site::new(options, &layout);
        let lifts = vec![LiftState::default(); layout.lifts.len()];
        Service {
            bank,
            site,
            layout,
            epoch_unix_s,
            conns: BTreeMap::new(),
            sessions: BTreeMap::new(),
            calls: BTreeMap::new(),
            lifts,
            next: 1,
            swallow: false,
            cancel_next: false,
            schedule: Vec::new(),
            out: Vec::new(),
        }
    }

    /// The bank.
    pub fn bank(&self) -> &B {
        &self.bank
    }

    /// The bank, to change it (a harness moving people).
    pub fn bank_mut(&mut self) -> &mut B {
        &mut self.bank
    }

    /// The site's ids.
    pub fn site(&self) -> &Site {
        &self.site
    }

    /// Calls in progress.
    pub fn active_calls(&self) -> usize {
        self.calls.len()
    }

    fn id(&mut self) -> u64 {
        self.next += 1;
        self.next
    }

    fn time(&self) -> String {
        protocol::iso8601(self.epoch_unix_s + self.bank.now())
    }

    /// Registers a connection whose token grants `scopes`; returns its id.
    pub fn open(&mut self, scopes: Vec<String>) -> u64 {
        let conn = self.id();
        let session = format!("anon-{conn}");
        self.sessions.insert(session.clone(), Session { conn: Some(conn), ..Session::default() });
        self.conns.insert(conn, Conn { session, scopes, request_ids: BTreeSet::new(), generated: 0 });
        conn
    }

    /// Forgets a connection: its unnamed session's calls die with it, a named session waits
    /// to be resumed.
    pub fn close(&mut self, conn: u64) {
        let Some(c) = self.conns.remove(&conn) else { return };
        let now = self.bank.now();
        let named = match self.sessions.get_mut(&c.session) {
            Some(s) if s.conn == Some(conn) => {
                s.conn = None;
                s.detached_at = now;
                s.named
            }
            _ => return,
        };
        if !named {
            self.sessions.remove(&c.session);
            let dead: Vec<u64> = self.calls.iter().filter(|(_, k)| k.session == c.session).map(|(&id, _)| id).collect();
            for id in dead {
                self.calls.remove(&id);
            }
        }
    }

    /// Schedules `fault` at bank time `at_s` (at once when it has passed); a fault naming
    /// a lift the bank does not have is refused.
    pub fn schedule(&mut self, at_s: f64, fault: Fault) -> Result<(), String> {
        let lift = match &fault {
            Fault::OutOfService { lift } | Fault::BackInService { lift } | Fault::SkipFloor { lift } => Some(*lift),
            Fault::DoorHeld { lift, .. } => Some(*lift),
            _ => None,
        };
        if let Some(l) = lift.filter(|&l| l >= self.lifts.len()) {
            return Err(format!("lift {} does not exist (the bank has {})", l + 1, self.lifts.len()));
        }
        self.schedule.push((at_s, fault));
        Ok(())
    }

    /// Injects `fault` now.
    pub fn inject(&mut self, fault: Fault) {
        let now = self.bank.now();
        match fault {
            Fault::DropConnections => {
                let all: Vec<u64> = self.conns.keys().copied().collect();
                for conn in all {
                    self.out.push(Out::Drop { conn });
                    self.close(conn);
                }
            }
            Fault::SwallowNextReply => self.swallow = true,
            Fault::CancelNextCall => self.cancel_next = true,
            Fault::OutOfService { lift } if lift < self.lifts.len() => {
                self.lifts[lift].out_of_service = true;
                self.publish_status(lift);
                let ids: Vec<u64> = self.calls.iter().filter(|(_, c)| c.lift == Some(lift)).map(|(&i, _)| i).collect();
                for id in ids {
                    self.cancel(id, "cannot_serve_now");
                }
            }
            Fault::BackInService { lift } if lift < self.lifts.len() => {
                self.lifts[lift].out_of_service = false;
                self.publish_status(lift);
            }
            Fault::DoorHeld { lift, seconds } if lift < self.lifts.len() => {
                let l = &mut self.lifts[lift];
                if l.open_since.is_some() {
                    l.person_until = now + seconds;
                } else {
                    l.person_pending = seconds;
                }
            }
            Fault::SkipFloor { lift } if lift < self.lifts.len() => {
                if let Some(k) = self.bank.car(lift).next_stop {
                    self.bank.skip(lift, k);
                }
            }
            Fault::ExpireTokens => self.out.push(Out::ExpireTokens),
            _ => {}
        }
    }

    /// Takes what the transport must do.
    pub fn take(&mut self) -> Vec<Out> {
        std::mem::take(&mut self.out)
    }

    fn send(&mut self, conn: u64, text: String) {
        self.out.push(Out::Frame { conn, text });
    }

    fn session_of(&self, conn: u64) -> Option<String> {
        self.conns.get(&conn).map(|c| c.session.clone())
    }

    /// Sends `frames` as the reply to `rid` of `conn` (remembered for replays) unless a
    /// fault swallows it.
    fn answer(&mut self, conn: u64, rid: &str, frames: Vec<String>) {
        if let Some(s) = self.session_of(conn).and_then(|s| self.sessions.get_mut(&s)) {
            s.replies.insert(rid.to_string(), frames.clone());
            while s.replies.len() > 256 {
                s.replies.pop_first();
            }
        }
        if std::mem::take(&mut self.swallow) {
            return;
        }
        for f in frames {
            self.send(conn, f);
        }
    }

    fn connection_id(conn: u64) -> String {
        format!("conn-{conn}")
    }

    fn refuse(&mut self, conn: u64, r: Refusal) {
        let rid = r.request_id.map(|r| r.value).unwrap_or(Value::Null);
        let data = json!({ "time": self.time() });
        let f = reply(&Self::connection_id(conn), &rid, r.status, Some(&r.message), data);
        self.send(conn, f);
    }

    /// Handles one text frame from `conn`.
    pub fn handle(&mut self, conn: u64, frame: &str) {
        if !self.conns.contains_key(&conn) {
            return;
        }
        match protocol::parse(frame) {
            Err(r) => self.refuse(conn, r),
            Ok(env) => {
                if let Err(r) = self.request(conn, env) {
                    self.refuse(conn, r);
                }
            }
        }
    }

    fn request(&mut self, conn: u64, env: Envelope) -> Result<(), Refusal> {
        let rid = match env.request_id.clone() {
            Some(r) => r,
            None => {
                let c = self.conns.get_mut(&conn).ok_or_else(|| refusal(None, 404, "unknown connection"))?;
                c.generated += 1;
                let key = format!("gen-{}", c.generated);
                RequestId { value: json!(key), key }
            }
        };
        let opt = Some(rid.clone());
        // A session's repeated request (a client resending after a reconnect) gets its
        // first reply again: calls are idempotent by request id.
        let session = self.session_of(conn).unwrap_or_default();
        if let Some(frames) = self.sessions.get(&session).and_then(|s| s.replies.get(&rid.key)).cloned() {
            let c = self.conns.get_mut(&conn).ok_or_else(|| refusal(None, 404, "unknown connection"))?;
            if !c.request_ids.insert(rid.key.clone()) {
                return Err(refusal(opt, 409, &format!("duplicate requestId `{}` on this connection", rid.key)));
            }
            for f in frames {
                self.send(conn, f);
            }
            return Ok(());
        }
        let c = self.conns.get_mut(&conn).ok_or_else(|| refusal(None, 404, "unknown connection"))?;
        if !c.request_ids.insert(rid.key.clone()) {
            return Err(refusal(opt, 409, &format!("duplicate requestId `{}` on this connection", rid.key)));
        }
        if let Some(b) = &env.building
            && b != &self.site.building_id
        {
            return Err(refusal(
                opt,
                404,
                &format!("unknown buildingId `{b}` (this site is `{}`)", self.site.building_id),
            ));
        }
        let cid = Self::connection_id(conn);
        let time = self.time();
        match env.request {
            Request::CreateSession => {
                let name = format!("session-{}", self.id());
                let s = self.sessions.remove(&session).unwrap_or_default();
                self.sessions.insert(name.clone(), Session { named: true, ..s });
                if let Some(c) = self.conns.get_mut(&conn) {
                    c.session = name.clone();
                }
                let f = reply(&cid, &rid.value, 201, None, json!({ "time": time, "sessionId": name }));
                self.answer(conn, &rid.key, vec![f]);
            }
            Request::ResumeSession { session_id, resend_s } => {
                let now = self.bank.now();
                let Some(target) = self.sessions.get(&session_id).filter(|s| s.named) else {
                    return Err(refusal(opt, 404, &format!("unknown sessionId `{session_id}`")));
                };
                if let Some(old) = target.conn.filter(|&o| o != conn) {
                    self.out.push(Out::Close { conn: old, code: 4000, reason: "session resumed elsewhere".into() });
                    self.conns.remove(&old);
                }
                // The new connection's own unnamed session hands over what it had.
                let mine = self.sessions.remove(&session).filter(|_| session != session_id).unwrap_or_default();
                for c in self.calls.values_mut().filter(|c| c.session == session) {
                    c.session = session_id.clone();
                }
                let target =
                    self.sessions.get_mut(&session_id).ok_or_else(|| refusal(None, 404, "session vanished"))?;
                target.conn = Some(conn);
                target.subs.extend(mine.subs);
                let resend: Vec<String> =
                    target.log.iter().filter(|(t, _)| *t >= now - resend_s).map(|(_, f)| f.clone()).collect();
                if let Some(c) = self.conns.get_mut(&conn) {
                    c.session = session_id.clone();
                }
                let f = reply(&cid, &rid.value, 201, None, json!({ "time": time, "sessionId": session_id }));
                self.answer(conn, &rid.key, vec![f]);
                for f in resend {
                    self.send(conn, f);
                }
            }
            Request::Common { group, call } => {
                self.group(&group, &opt)?;
                let ack = reply(&cid, &rid.value, 201, None, json!({ "time": time }));
                let (name, data) = match call {
                    CommonCall::Config => ("config", self.config_data()),
                    CommonCall::Actions => ("actions", self.actions_data()),
                    CommonCall::Ping => ("ping", json!({ "time": time, "request_id": rid.value })),
                };
                let res = result("common-api", name, &cid, &rid.value, data);
                self.answer(conn, &rid.key, vec![ack, res]);
            }
            Request::Action { group, area, terminal, call } => {
                let g = self.group(&group, &opt)?;
                self.scope(conn, g, &opt)?;
                if !self.site.options.terminals.contains(&terminal) {
                    return Err(refusal(opt, 400, &format!("unknown `payload.terminal` {terminal}")));
                }
                if !self.site.options.destination_actions.contains(&call.action) {
                    return Err(refusal(
                        opt,
                        400,
                        &format!("unknown `payload.call.action` {} (see actions)", call.action),
                    ));
                }
                let from = self.landing(area, g, "payload.area", &opt)?;
                let dest = call
                    .destination
                    .ok_or_else(|| refusal(opt.clone(), 400, "missing field `payload.call.destination`"))?;
                let to = self.landing(dest, g, "payload.call.destination", &opt)?;
                if from == to {
                    return Err(refusal(opt, 400, "`payload.call.destination` equals `payload.area`"));
                }
                let mut allowed = Vec::new();
                for a in &call.allowed_lifts {
                    match self.site.lift_of_deck(*a) {
                        Some(l) if self.site.lifts[l].0 == g => allowed.push(l),
                        _ => {
                            return Err(refusal(
                                opt,
                                400,
                                &format!("unknown deck area {a} in `payload.call.allowed_lifts`"),
                            ));
                        }
                    }
                }
                let id = self.id();
                let register_at = self.bank.now() + call.delay_s;
                self.calls.insert(
                    id,
                    Call {
                        session: session.clone(),
                        group: g,
                        from,
                        to,
                        lift: None,
                        phase: Phase::Allocating,
                        register_at,
                        size: call.group_size,
                        allowed,
                        last: None,
                    },
                );
                let ack = reply(&cid, &rid.value, 201, None, json!({ "time": time, "session_id": id }));
                let data = json!({ "time": time, "request_id": rid.value, "success": true, "session_id": id });
                let res = result("lift-call-api-v2", "action", &cid, &rid.value, data);
                self.answer(conn, &rid.key, vec![ack, res]);
                self.call_state(id, "being_allocated", json!({}));
            }
            Request::HoldOpen { group, lift_deck, served_area, hard_time, soft_time } => {
                let g = self.group(&group, &opt)?;
                self.scope(conn, g, &opt)?;
                let lift =
                    self.site.lift_of_deck(lift_deck).filter(|&l| self.site.lifts[l].0 == g).ok_or_else(|| {
                        refusal(opt.clone(), 400, &format!("unknown `payload.lift_deck` {lift_deck}"))
                    })?;
                let k = self.site.floor_of_area(served_area).filter(|k| self.site.served[lift].contains(k));
                let Some(k) = k else {
                    return Err(refusal(
                        opt,
                        400,
                        &format!("`payload.served_area` {served_area} is not served by this deck"),
                    ));
                };
                let now = self.bank.now();
                let car = self.bank.car(lift);
                if car.floor != Some(k) || car.motion != Motion::Standing {
                    return Err(refusal(opt, 409, "the car does not stand at `payload.served_area`"));
                }
                let l = &mut self.lifts[lift];
                l.hard_until = now + hard_time;
                l.soft_until = now + hard_time + soft_time;
                if hard_time + soft_time > 0.0 && car.door != DoorState::Opened {
                    self.bank.stop_at(lift, k);
                }
                let ack = reply(&cid, &rid.value, 201, None, json!({ "time": time }));
                self.answer(conn, &rid.key, vec![ack]);
            }
            Request::Delete { group, session_id } => {
                self.group(&group, &opt)?;
                match self.calls.get(&session_id) {
                    None => return Err(refusal(opt, 404, &format!("no call with session_id {session_id}"))),
                    Some(c) if c.phase == Phase::Riding || c.phase == Phase::Arriving => {
                        return Err(refusal(opt, 409, "the call is being served (the passenger is aboard)"));
                    }
                    Some(_) => {}
                }
                let ack = reply(&cid, &rid.value, 202, None, json!({ "time": time, "session_id": session_id }));
                self.answer(conn, &rid.key, vec![ack]);
                self.cancel(session_id, "cancelled_by_client");
            }
            Request::Monitor { group, sub: _, duration_s, subtopics } => {
                let g = self.group(&group, &opt)?;
                self.scope(conn, g, &opt)?;
                if duration_s > self.site.options.max_subscription_s {
                    return Err(refusal(
                        opt,
                        400,
                        &format!(
                            "`payload.duration` {duration_s} s exceeds {} s",
                            self.site.options.max_subscription_s
                        ),
                    ));
                }
                let until = self.bank.now() + duration_s;
                if let Some(s) = self.sessions.get_mut(&session) {
                    for t in &subtopics {
                        s.subs.retain(|x| &x.pattern != t);
                        s.subs.push(Sub { pattern: t.clone(), until });
                    }
                }
                let ack = reply(&cid, &rid.value, 201, None, json!({ "time": time }));
                self.answer(conn, &rid.key, vec![ack]);
                // A new subscriber learns the present state of what it asked for: its
                // session's calls (a client that subscribes after its call, as KONE's
                // examples do, still sees `being_allocated`) and the lifts.
                let states: Vec<(String, Value)> =
                    self.calls.values().filter(|c| c.session == session).filter_map(|c| c.last.clone()).collect();
                for (topic, data) in states {
                    if subtopics.iter().any(|p| protocol::topic_matches(p, &topic)) {
                        self.send(conn, event(&topic, data));
                    }
                }
                for lift in 0..self.lifts.len() {
                    let car = self.bank.car(lift);
                    for (topic, data) in self.lift_frames(lift, &car, None) {
                        if subtopics.iter().any(|p| protocol::topic_matches(p, &topic)) {
                            self.send(conn, event(&topic, data));
                        }
                    }
                }
            }
        }
        Ok(())
    }

    fn group(&self, id: &str, rid: &Option<RequestId>) -> Result<usize, Refusal> {
        self.site.group_index(id).ok_or_else(|| refusal(rid.clone(), 404, &format!("unknown groupId `{id}`")))
    }

    fn scope(&self, conn: u64, g: usize, rid: &Option<RequestId>) -> Result<(), Refusal> {
        let b = &self.site.options.building;
        let gid = Site::group_id(g);
        let ok = self.conns.get(&conn).is_some_and(|c| {
            c.scopes.iter().any(|s| {
                ["callgiving/", "robotcall/", "call/", "robot/"].iter().any(|p| {
                    s.strip_prefix(p).is_some_and(|rest| rest == b || rest == format!("group:{b}:{gid}") || rest == "*")
                })
            })
        });
        if ok {
            Ok(())
        } else {
            Err(refusal(rid.clone(), 403, &format!("the token's scopes do not cover group {gid} of {b}")))
        }
    }

    fn landing(&self, area: u64, g: usize, name: &str, rid: &Option<RequestId>) -> Result<usize, Refusal> {
        self.site
            .floor_of_area(area)
            .filter(|k| self.site.groups[g].iter().any(|&l| self.site.served[l].contains(k)))
            .ok_or_else(|| refusal(rid.clone(), 400, &format!("unknown area {area} in `{name}` (area_does_not_exist)")))
    }

    fn config_data(&self) -> Value {
        let groups: Vec<Value> = self
            .site
            .groups
            .iter()
            .enumerate()
            .map(|(g, lifts)| {
                let floors: BTreeSet<usize> = lifts.iter().flat_map(|&l| self.site.served[l].iter().copied()).collect();
                json!({
                    "group_id": Site::group_id(g),
                    "name": self.layout.groups[g].name,
                    "terminals": self.site.options.terminals,
                    "lifts": lifts.iter().map(|&l| json!({
                        "lift_id": self.site.lifts[l].1,
                        "lift_name": self.layout.lifts[l].name,
                        "decks": [{ "area_id": self.site.lifts[l].2, "deck": 0 }],
                        "floors": self.site.served[l].iter().map(|&k| json!({
                            "group_floor_id": Site::group_floor_id(k), "landing": self.site.area(k),
                        })).collect::<Vec<_>>(),
                    })).collect::<Vec<_>>(),
                    "floors": floors.iter().map(|&k| json!({ "group_floor_id": Site::group_floor_id(k) })).collect::<Vec<_>>(),
                })
            })
            .collect();
        let destinations: Vec<Value> = (0..self.site.floors.len())
            .map(|k| {
                json!({
                    "area_id": self.site.area(k),
                    "group_floor_id": Site::group_floor_id(k),
                    "short_name": self.site.floors[k],
                    "exit": false,
                })
            })
            .collect();
        json!({ "time": self.time(), "groups": groups, "destinations": destinations })
    }

    fn actions_data(&self) -> Value {
        let mut types: Vec<Value> = self
            .site
            .options
            .destination_actions
            .iter()
            .map(|&a| json!({ "action_id": a, "action_type": "destination", "name": "Destination call", "disabled": false }))
            .collect();
        types.push(json!({ "action_id": 2001, "action_type": "landing", "name": "Landing call up", "disabled": true }));
        types.push(
            json!({ "action_id": 2002, "action_type": "landing", "name": "Landing call down", "disabled": true }),
        );
        json!({ "time": self.time(), "call_types": types })
    }

    fn publish(&mut self, topic: &str, data: Value) {
        let now = self.bank.now();
        let text = event(topic, data);
        let targets: Vec<u64> = self
            .sessions
            .values()
            .filter_map(|s| {
                let c = s.conn?;
                s.subs.iter().any(|x| x.until >= now && protocol::topic_matches(&x.pattern, topic)).then_some(c)
            })
            .collect();
        for c in targets {
            self.send(c, text.clone());
        }
    }

    fn call_state(&mut self, id: u64, state: &str, extra: Value) {
        let Some(c) = self.calls.get(&id) else { return };
        let now = self.bank.now();
        let mut data = json!({ "time": self.time(), "session_id": id, "state": state });
        if let Some(l) = c.lift {
            data["allocated_lift_deck"] = json!([self.site.lifts[l].2]);
        }
        if let (Some(o), Some(e)) = (data.as_object_mut(), extra.as_object()) {
            o.extend(e.clone());
        }
        let topic = format!("call_state/{id}/{state}");
        let text = event(&topic, data.clone());
        let session = c.session.clone();
        if let Some(c) = self.calls.get_mut(&id) {
            c.last = Some((topic.clone(), data.clone()));
        }
        if let Some(s) = self.sessions.get_mut(&session) {
            s.log.push_back((now, text));
            while s.log.len() > LOG_FRAMES {
                s.log.pop_front();
            }
        }
        self.publish(&topic, data);
    }

    fn cancel(&mut self, id: u64, reason: &str) {
        self.call_state(id, "cancelled", json!({ "cancel_reason": reason }));
        self.calls.remove(&id);
    }

    /// Advances the bank by `dt` seconds and produces the events it caused.
    pub fn advance(&mut self, dt: f64) {
        let now = self.bank.now();
        let due: Vec<Fault> = {
            let (due, rest): (Vec<_>, Vec<_>) =
                std::mem::take(&mut self.schedule).into_iter().partition(|(t, _)| *t <= now);
            self.schedule = rest;
            due.into_iter().map(|(_, f)| f).collect()
        };
        for f in due {
            self.inject(f);
        }
        self.bank.advance(dt);
        let now = self.bank.now();
        self.doors(now);
        // Lift events first: a call is `served` after its doors are seen open.
        self.monitor();
        self.dispatch(now);
        // Expired subscriptions and detached sessions go.
        for s in self.sessions.values_mut() {
            s.subs.retain(|x| x.until >= now);
        }
        self.sessions.retain(|_, s| s.conn.is_some() || now - s.detached_at < DETACHED_SESSION_S);
        let live: BTreeSet<String> = self.sessions.keys().cloned().collect();
        self.calls.retain(|_, c| live.contains(&c.session));
    }

    fn doors(&mut self, now: f64) {
        for lift in 0..self.lifts.len() {
            let car = self.bank.car(lift);
            let l = &mut self.lifts[lift];
            if car.door == DoorState::Opened {
                if l.open_since.is_none() {
                    l.open_since = Some(now);
                    if l.person_pending > 0.0 {
                        l.person_until = now + std::mem::take(&mut l.person_pending);
                    }
                }
            } else {
                l.open_since = None;
                l.nudging = false;
            }
            let robot = now < l.hard_until.max(l.soft_until);
            let person = now < l.person_until;
            let held = robot || person;
            if held != l.held {
                l.held = held;
                self.bank.hold_doors(lift, held);
            }
        }
    }

    fn dispatch(&mut self, now: f64) {
        let ids: Vec<u64> = self.calls.keys().copied().collect();
        for id in ids {
            let Some(c) = self.calls.get(&id).cloned() else { continue };
            match c.phase {
                Phase::Allocating if now >= c.register_at => {
                    if std::mem::take(&mut self.cancel_next) {
                        self.cancel(id, "no_lifts_available");
                        continue;
                    }
                    match self.choose(&c) {
                        None => self.cancel(id, "no_lifts_available"),
                        Some((lift, eta)) => {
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

    /// Destination dispatch: the car of the call's group that serves both floors, is in
    /// service, has room for the group, and arrives first.
    fn choose(&self, c: &Call) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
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
            if car.load + boarding + c.size > self.layout.lifts[lift].capacity {
                continue;
            }
            let eta = self.bank.eta(lift, c.from);
            if best.is_none_or(|(_, e)| eta < e) {
                best = Some((lift, eta));
            }
        }
        best
    }

    /// Monitoring frames of one lift: all of them when `last` is `None`, else those that
    /// changed since `last`.
    fn lift_frames(&self, lift: usize, car: &CarView, last: Option<&CarView>) -> Vec<(String, Value)> {
        let (_, id, deck) = self.site.lifts[lift];
        let time = self.time();
        let mut out = Vec::new();
        let dir = match car.direction {
            1 => "UP",
            -1 => "DOWN",
            _ => "NONE",
        };
        let motion = match car.motion {
            Motion::Standing => "STANDING",
            Motion::Starting => "STARTING",
            Motion::Moving => "MOVING",
            Motion::Decelerating => "DECELERATING",
        };
        let adv = car.next_stop.unwrap_or(car.nearest);
        if last.is_none_or(|l| l.motion != car.motion || l.nearest != car.nearest || l.direction != car.direction) {
            out.push((
                format!("lift_{id}/position"),
                json!({
                    "time": time, "dir": dir, "coll": dir, "moving_state": motion, "area": deck,
                    "cur": Site::group_floor_id(car.nearest), "adv": Site::group_floor_id(adv),
                    "door": car.floor.is_some(), "z_m": car.z_m,
                }),
            ));
        }
        if last.is_none_or(|x| x.door != car.door) {
            let state = match car.door {
                DoorState::Closed => "CLOSED",
                DoorState::Opening => "OPENING",
                DoorState::Opened => "OPENED",
                DoorState::Closing => "CLOSING",
            };
            out.push((
                format!("lift_{id}/doors"),
                json!({ "time": time, "area": deck, "landing": self.site.area(car.nearest), "lift_side": 1, "state": state }),
            ));
        }
        if last.is_none() {
            out.push((format!("lift_{id}/status"), self.status_data(lift)));
        }
        if last.is_none_or(|x| x.next_stop != car.next_stop) || last.is_none_or(|x| x.load != car.load) {
            let next = car.next_stop.map(|k| self.site.area(k));
            let eta =
                car.next_stop.map(|k| protocol::iso8601(self.epoch_unix_s + self.bank.now() + self.bank.eta(lift, k)));
            let load = 100.0 * car.load as f64 / self.layout.lifts[lift].capacity.max(1) as f64;
            out.push((
                format!("lift_{id}/next_stop_eta"),
                json!({ "time": time, "eta": eta, "decks": { "area": deck, "next_stop": next,
                    "current_position": self.site.area(car.nearest), "load_percentage": load.round() } }),
            ));
        }
        if let (Some(last), Some(k)) = (last, car.next_stop)
            && car.motion == Motion::Decelerating
            && last.motion != Motion::Decelerating
        {
            let mine = |f: &dyn Fn(&Call) -> bool| -> Vec<u64> {
                self.calls.iter().filter(|(_, c)| c.lift == Some(lift) && f(c)).map(|(&i, _)| i).collect()
            };
            let inbound = mine(&|c| c.from == k && c.phase == Phase::Fixed);
            let outbound = mine(&|c| c.to == k && matches!(c.phase, Phase::Riding | Phase::Arriving));
            out.push((
                format!("lift_{id}/stopping"),
                json!({ "time": time, "decks": { "area": deck, "doors": [{ "landing": self.site.area(k), "lift_side": 1,
                    "inbound": inbound, "outbound": outbound }] } }),
            ));
        }
        out
    }

    fn publish_status(&mut self, lift: usize) {
        let d = self.status_data(lift);
        self.publish(&format!("lift_{}/status", self.site.lifts[lift].1), d);
    }

    fn status_data(&self, lift: usize) -> Value {
        let deck = self.site.lifts[lift].2;
        let oos = self.lifts[lift].out_of_service;
        json!({
            "time": self.time(),
            "fault_active": oos,
            "lift_mode": if oos { -1 } else { 0 },
            "nominal_speed": self.layout.lifts[lift].nominal_speed_mps,
            "decks": [{ "area": deck, "alarm": false }],
        })
    }

    fn monitor(&mut self) {
        let now = self.bank.now();
        for lift in 0..self.lifts.len() {
            let car = self.bank.car(lift);
            let last = self.lifts[lift].last.clone();
            let frames = match &last {
                None => Vec::new(),
                Some(l) => self.lift_frames(lift, &car, Some(l)),
            };
            for (t, d) in frames {
                self.publish(&t, d);
            }
            // Doors held open by someone in the doorway past the dwell: nudging.
            let (_, id, deck) = self.site.lifts[lift];
            let l = &self.lifts[lift];
            if now < l.person_until && !l.nudging && l.open_since.is_some_and(|t| now - t > 1.0) {
                self.lifts[lift].nudging = true;
                let d = json!({ "time": self.time(), "area": deck, "landing": self.site.area(car.nearest),
                    "lift_side": 1, "state": "NUDGING" });
                self.publish(&format!("lift_{id}/doors"), d);
            }
            self.lifts[lift].last = Some(car);
        }
    }
}

fn refusal(rid: Option<RequestId>, status: u16, message: &str) -> Refusal {
    Refusal { request_id: rid, status, message: message.to_string() }
}

/// Reads a fault as the CLI and the test endpoint write it: `KIND[:LIFT[:SECONDS]][@T]`,
/// lifts numbered from 1 in layout order, `T` the bank time (s) it strikes at (0 = now):
/// `drop`, `no-reply`, `cancel`, `out-of-service:L`, `in-service:L`, `door-held:L:S`,
/// `skip-floor:L`, `expire-token`.
pub fn parse_fault(spec: &str) -> Result<(f64, Fault), String> {
    let (body, at) = match spec.split_once('@') {
        Some((b, t)) => (
            b,
            t.parse::<f64>()
                .ok()
                .filter(|t| t.is_finite() && *t >= 0.0)
                .ok_or(format!("bad time `{t}` in `{spec}`"))?,
        ),
        None => (spec, 0.0),
    };
    let mut parts = body.split(':');
    let kind = parts.next().unwrap_or_default();
    let lift = |p: Option<&str>| -> Result<usize, String> {
        p.and_then(|x| x.parse::<usize>().ok())
            .filter(|&l| l >= 1)
            .map(|l| l - 1)
            .ok_or(format!("`{spec}`: expected a lift number from 1"))
    };
    let fault = match kind {
        "drop" => Fault::DropConnections,
        "no-reply" => Fault::SwallowNextReply,
        "cancel" => Fault::CancelNextCall,
        "out-of-service" => Fault::OutOfService { lift: lift(parts.next())? },
        "in-service" => Fault::BackInService { lift: lift(parts.next())? },
        "door-held" => {
            let l = lift(parts.next())?;
            let s = parts.next().and_then(|s| s.parse::<f64>().ok()).filter(|s| s.is_finite() && *s > 0.0);
            Fault::DoorHeld { lift: l, seconds: s.ok_or(format!("`{spec}`: expected door-held:LIFT:SECONDS"))? }
        }
        "skip-floor" => Fault::SkipFloor { lift: lift(parts.next())? },
        "expire-token" => Fault::ExpireTokens,
        other => {
            return Err(format!(
                "unknown fault `{other}` (drop, no-reply, cancel, out-of-service:L, in-service:L, door-held:L:S, skip-floor:L, expire-token)"
            ));
        }
    };
    if parts.next().is_some() {
        return Err(format!("`{spec}`: too many fields"));
    }
    Ok((at, fault))
}
