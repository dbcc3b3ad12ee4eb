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
use crate::fault::Fault;
use crate::protocol::{self, CallSpec, CommonCall, Envelope, Refusal, Request, RequestId, event, reply, result};
use crate::site::{Site, SiteOptions};

mod dispatch;
mod monitor;
use serde_json::{Value, json};
use std::collections::{BTreeMap, BTreeSet, HashSet, VecDeque};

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
    /// The id clients know the call by (`session_id` on the wire, in `call_state/<id>/…`);
    /// the map's key is the service's own arrival order.
    public: u64,
    session: String,
    group: usize,
    from: usize,
    to: usize,
    lift: Option<usize>,
    phase: Phase,
    register_at: f64,
    size: u32,
    allowed: Vec<usize>,
    /// Every state sent so far, (topic, data) in order (a call has at most six), for new
    /// subscribers.
    states: Vec<(String, Value)>,
}

#[derive(Clone, Debug)]
struct Sub {
    /// The group subscribed to: topics name lifts by their id within the group
    /// (`lift_1/doors`), so a subscription hears its own group's lifts and calls only.
    group: usize,
    pattern: String,
    until: f64,
}

#[derive(Clone, Debug, Default)]
struct Session {
    named: bool,
    /// The scopes it was opened with: a detached session is resumed only by a connection
    /// whose scopes cover these (a live one only by a connection of its connection's
    /// principal).
    scopes: Vec<String>,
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
    principal: String,
    scopes: Vec<String>,
    /// Request ids seen, oldest first (at most `max_request_ids`), and the same as a set.
    request_order: VecDeque<String>,
    request_ids: HashSet<String>,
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

/// What every request handler needs: who asked, with which id, in which session.
struct Ctx {
    conn: u64,
    rid: RequestId,
    opt: Option<RequestId>,
    session: String,
    cid: String,
    time: String,
}

/// Seconds a named session without a connection is kept.
const DETACHED_SESSION_S: f64 = 300.0;
/// Call-state frames kept per session for resends.
const LOG_FRAMES: usize = 64;

/// Where the ids clients see come from: the service's own counter (deterministic, for a
/// harness in one process) or a source the transport gives ([`Service::set_id_source`];
/// the server's is the operating system's random numbers, so no id can be guessed).
type IdSource = Box<dyn FnMut() -> u64 + Send>;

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
    ids: Option<IdSource>,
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
            ids: None,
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

    /// Draws the ids clients see (call and session ids) from `source` instead of the
    /// service's counter. The server gives 64 random bits a draw: a call id is then one of
    /// 2^53 (JSON-safe integers), a session id 128 bits, neither guessable. The service's
    /// own order (dispatch, events) stays its counter's, so a source changes no behaviour.
    pub fn set_id_source(&mut self, source: impl FnMut() -> u64 + Send + 'static) {
        self.ids = Some(Box::new(source));
    }

    /// A call id no call in progress has (never 0).
    fn public_call_id(&mut self, seq: u64) -> u64 {
        let Some(src) = self.ids.as_mut() else { return seq };
        loop {
            let id = src() & ((1u64 << 53) - 1);
            if id != 0 && !self.calls.values().any(|c| c.public == id) {
                return id;
            }
        }
    }

    /// A session name no session has.
    fn session_name(&mut self, seq: u64) -> String {
        let Some(src) = self.ids.as_mut() else { return format!("session-{seq}") };
        loop {
            let name = format!("session-{:016x}{:016x}", src(), src());
            if !self.sessions.contains_key(&name) {
                return name;
            }
        }
    }

    /// The service's key of the call clients know as `public`.
    fn call_key(&self, public: u64) -> Option<u64> {
        self.calls.iter().find(|(_, c)| c.public == public).map(|(&k, _)| k)
    }

    fn time(&self) -> String {
        protocol::iso8601(self.epoch_unix_s + self.bank.now())
    }

    /// Registers a connection whose token grants `scopes`; returns its id.
    pub fn open(&mut self, scopes: Vec<String>) -> u64 {
        self.open_as(scopes, String::new())
    }

    /// Registers a connection of `principal` (the server passes its token: who may take
    /// over a live session) whose token grants `scopes`; returns its id.
    pub fn open_as(&mut self, scopes: Vec<String>, principal: String) -> u64 {
        let conn = self.id();
        let session = format!("anon-{conn}");
        let s = Session { conn: Some(conn), scopes: scopes.clone(), ..Session::default() };
        self.sessions.insert(session.clone(), s);
        let c = Conn {
            session,
            principal,
            scopes,
            request_order: VecDeque::new(),
            request_ids: HashSet::new(),
            generated: 0,
        };
        self.conns.insert(conn, c);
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
        let o = &self.site.options;
        let (max_ids, max_len) = (o.max_request_ids, o.max_request_id_bytes);
        if rid.key.len() > max_len {
            return Err(refusal(None, 400, &format!("`requestId` of {} bytes exceeds {max_len} bytes", rid.key.len())));
        }
        // A session's repeated request (a client resending after a reconnect) gets its
        // first reply again: calls are idempotent by request id.
        let session = self.session_of(conn).unwrap_or_default();
        let replay = self.sessions.get(&session).and_then(|s| s.replies.get(&rid.key)).cloned();
        let c = self.conns.get_mut(&conn).ok_or_else(|| refusal(None, 404, "unknown connection"))?;
        if !c.request_ids.insert(rid.key.clone()) {
            return Err(refusal(opt, 409, &format!("duplicate requestId `{}` on this connection", rid.key)));
        }
        c.request_order.push_back(rid.key.clone());
        while c.request_order.len() > max_ids.max(1) {
            if let Some(old) = c.request_order.pop_front() {
                c.request_ids.remove(&old);
            }
        }
        if let Some(frames) = replay {
            for f in frames {
                self.send(conn, f);
            }
            return Ok(());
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
        let cx = Ctx { conn, rid: rid.clone(), opt, session, cid: Self::connection_id(conn), time: self.time() };
        match env.request {
            Request::CreateSession => self.create_session(&cx),
            Request::ResumeSession { session_id, resend_s } => self.resume_session(&cx, session_id, resend_s),
            Request::Common { group, call } => self.common(&cx, group, call),
            Request::Action { group, area, terminal, call } => self.action(&cx, group, area, terminal, call),
            Request::HoldOpen { group, lift_deck, served_area, hard_time, soft_time } => {
                self.hold_open(&cx, group, lift_deck, served_area, hard_time, soft_time)
            }
            Request::Delete { group, session_id } => self.delete(&cx, group, session_id),
            Request::Monitor { group, sub: _, duration_s, subtopics } => {
                self.subscribe(&cx, group, duration_s, subtopics)
            }
        }
    }

    fn create_session(&mut self, cx: &Ctx) -> Result<(), Refusal> {
        let seq = self.id();
        let name = self.session_name(seq);
        let s = self.sessions.remove(&cx.session).unwrap_or_default();
        self.sessions.insert(name.clone(), Session { named: true, ..s });
        if let Some(c) = self.conns.get_mut(&cx.conn) {
            c.session = name.clone();
        }
        let f = reply(&cx.cid, &cx.rid.value, 201, None, json!({ "time": cx.time, "sessionId": name }));
        self.answer(cx.conn, &cx.rid.key, vec![f]);
        Ok(())
    }

    fn resume_session(&mut self, cx: &Ctx, session_id: String, resend_s: f64) -> Result<(), Refusal> {
        let now = self.bank.now();
        let Some(target) = self.sessions.get(&session_id).filter(|s| s.named) else {
            return Err(refusal(cx.opt.clone(), 404, &format!("unknown sessionId `{session_id}`")));
        };
        let me = self.conns.get(&cx.conn).ok_or_else(|| refusal(None, 404, "unknown connection"))?;
        let holder = target.conn.filter(|&o| o != cx.conn).and_then(|o| self.conns.get(&o));
        if holder.is_some_and(|h| h.principal != me.principal) {
            // Only the session's own token may take it over while it is connected (a client
            // whose token was renewed reconnects after its old socket closed).
            return Err(refusal(cx.opt.clone(), 409, "the session is live on another connection of another token"));
        }
        if let Some(missing) = target.scopes.iter().find(|s| !me.scopes.contains(s)) {
            return Err(refusal(
                cx.opt.clone(),
                403,
                &format!("the token's scopes do not cover the session's `{missing}`"),
            ));
        }
        if let Some(old) = target.conn.filter(|&o| o != cx.conn) {
            self.out.push(Out::Close { conn: old, code: 4000, reason: "session resumed elsewhere".into() });
            self.conns.remove(&old);
        }
        // The new connection's own unnamed session hands over what it had.
        let mine = self.sessions.remove(&cx.session).filter(|_| cx.session != session_id).unwrap_or_default();
        for c in self.calls.values_mut().filter(|c| c.session == cx.session) {
            c.session = session_id.clone();
        }
        let target = self.sessions.get_mut(&session_id).ok_or_else(|| refusal(None, 404, "session vanished"))?;
        target.conn = Some(cx.conn);
        target.subs.extend(mine.subs);
        let resend: Vec<String> =
            target.log.iter().filter(|(t, _)| *t >= now - resend_s).map(|(_, f)| f.clone()).collect();
        if let Some(c) = self.conns.get_mut(&cx.conn) {
            c.session = session_id.clone();
        }
        let f = reply(&cx.cid, &cx.rid.value, 201, None, json!({ "time": cx.time, "sessionId": session_id }));
        self.answer(cx.conn, &cx.rid.key, vec![f]);
        for f in resend {
            self.send(cx.conn, f);
        }
        Ok(())
    }

    fn common(&mut self, cx: &Ctx, group: String, call: CommonCall) -> Result<(), Refusal> {
        self.group(&group, &cx.opt)?;
        let ack = reply(&cx.cid, &cx.rid.value, 201, None, json!({ "time": cx.time }));
        let (name, data) = match call {
            CommonCall::Config => ("config", self.config_data()),
            CommonCall::Actions => ("actions", self.actions_data()),
            CommonCall::Ping => ("ping", json!({ "time": cx.time, "request_id": cx.rid.value })),
        };
        let res = result("common-api", name, &cx.cid, &cx.rid.value, data);
        self.answer(cx.conn, &cx.rid.key, vec![ack, res]);
        Ok(())
    }

    fn action(&mut self, cx: &Ctx, group: String, area: u64, terminal: u64, call: CallSpec) -> Result<(), Refusal> {
        let g = self.group(&group, &cx.opt)?;
        self.scope(cx.conn, g, &cx.opt)?;
        if !self.site.options.terminals.contains(&terminal) {
            return Err(refusal(cx.opt.clone(), 400, &format!("unknown `payload.terminal` {terminal}")));
        }
        if !self.site.options.destination_actions.contains(&call.action) {
            return Err(refusal(
                cx.opt.clone(),
                400,
                &format!("unknown `payload.call.action` {} (see actions)", call.action),
            ));
        }
        let from = self.landing(area, g, "payload.area", &cx.opt)?;
        let dest =
            call.destination.ok_or_else(|| refusal(cx.opt.clone(), 400, "missing field `payload.call.destination`"))?;
        let to = self.landing(dest, g, "payload.call.destination", &cx.opt)?;
        if from == to {
            return Err(refusal(cx.opt.clone(), 400, "`payload.call.destination` equals `payload.area`"));
        }
        let mut allowed = Vec::new();
        for a in &call.allowed_lifts {
            match self.site.lift_of_deck(*a) {
                Some(l) if self.site.lifts[l].0 == g => allowed.push(l),
                _ => {
                    return Err(refusal(
                        cx.opt.clone(),
                        400,
                        &format!("unknown deck area {a} in `payload.call.allowed_lifts`"),
                    ));
                }
            }
        }
        let max = self.site.options.max_calls_per_session;
        if self.calls.values().filter(|c| c.session == cx.session).count() >= max {
            return Err(refusal(cx.opt.clone(), 429, &format!("the session has {max} calls in progress (the limit)")));
        }
        let key = self.id();
        let id = self.public_call_id(key);
        let register_at = self.bank.now() + call.delay_s;
        self.calls.insert(
            key,
            Call {
                public: id,
                session: cx.session.clone(),
                group: g,
                from,
                to,
                lift: None,
                phase: Phase::Allocating,
                register_at,
                size: call.group_size,
                allowed,
                states: Vec::new(),
            },
        );
        let ack = reply(&cx.cid, &cx.rid.value, 201, None, json!({ "time": cx.time, "session_id": id }));
        let data = json!({ "time": cx.time, "request_id": cx.rid.value, "success": true, "session_id": id });
        let res = result("lift-call-api-v2", "action", &cx.cid, &cx.rid.value, data);
        self.answer(cx.conn, &cx.rid.key, vec![ack, res]);
        self.call_state(key, "being_allocated", json!({}));
        Ok(())
    }

    fn hold_open(
        &mut self,
        cx: &Ctx,
        group: String,
        lift_deck: u64,
        served_area: u64,
        hard_time: f64,
        soft_time: f64,
    ) -> Result<(), Refusal> {
        let g = self.group(&group, &cx.opt)?;
        self.scope(cx.conn, g, &cx.opt)?;
        let lift = self
            .site
            .lift_of_deck(lift_deck)
            .filter(|&l| self.site.lifts[l].0 == g)
            .ok_or_else(|| refusal(cx.opt.clone(), 400, &format!("unknown `payload.lift_deck` {lift_deck}")))?;
        let k = self.site.floor_of_area(served_area).filter(|k| self.site.served[lift].contains(k));
        let Some(k) = k else {
            return Err(refusal(
                cx.opt.clone(),
                400,
                &format!("`payload.served_area` {served_area} is not served by this deck"),
            ));
        };
        let now = self.bank.now();
        let car = self.bank.car(lift);
        if car.floor != Some(k) || car.motion != Motion::Standing {
            return Err(refusal(cx.opt.clone(), 409, "the car does not stand at `payload.served_area`"));
        }
        let l = &mut self.lifts[lift];
        l.hard_until = now + hard_time;
        l.soft_until = now + hard_time + soft_time;
        if hard_time + soft_time > 0.0 && car.door != DoorState::Opened {
            self.bank.stop_at(lift, k);
        }
        let ack = reply(&cx.cid, &cx.rid.value, 201, None, json!({ "time": cx.time }));
        self.answer(cx.conn, &cx.rid.key, vec![ack]);
        Ok(())
    }

    fn delete(&mut self, cx: &Ctx, group: String, session_id: u64) -> Result<(), Refusal> {
        let g = self.group(&group, &cx.opt)?;
        self.scope(cx.conn, g, &cx.opt)?;
        // Another session's call is as unknown as one that does not exist (no probing).
        let key = self.call_key(session_id).filter(|k| self.calls[k].session == cx.session && self.calls[k].group == g);
        let Some(key) = key else {
            return Err(refusal(cx.opt.clone(), 404, &format!("no call with session_id {session_id} in this session")));
        };
        if matches!(self.calls[&key].phase, Phase::Riding | Phase::Arriving) {
            return Err(refusal(cx.opt.clone(), 409, "the call is being served (the passenger is aboard)"));
        }
        let ack = reply(&cx.cid, &cx.rid.value, 202, None, json!({ "time": cx.time, "session_id": session_id }));
        self.answer(cx.conn, &cx.rid.key, vec![ack]);
        self.cancel(key, "cancelled_by_client");
        Ok(())
    }

    fn subscribe(&mut self, cx: &Ctx, group: String, duration_s: f64, subtopics: Vec<String>) -> Result<(), Refusal> {
        let g = self.group(&group, &cx.opt)?;
        self.scope(cx.conn, g, &cx.opt)?;
        if duration_s > self.site.options.max_subscription_s {
            return Err(refusal(
                cx.opt.clone(),
                400,
                &format!("`payload.duration` {duration_s} s exceeds {} s", self.site.options.max_subscription_s),
            ));
        }
        let now = self.bank.now();
        let until = now + duration_s;
        let max = self.site.options.max_subscriptions_per_session;
        let Some(s) = self.sessions.get_mut(&cx.session) else {
            return Err(refusal(cx.opt.clone(), 404, "unknown session"));
        };
        let held = |s: &Session, t: &String| s.subs.iter().any(|x| x.group == g && &x.pattern == t && x.until >= now);
        // A pattern the session already holds is renewed; only the others are new.
        let fresh: Vec<String> = subtopics.iter().filter(|t| !held(s, t)).cloned().collect();
        let kept = s.subs.iter().filter(|x| x.group != g || !subtopics.contains(&x.pattern)).count();
        if kept + subtopics.len() > max {
            return Err(refusal(cx.opt.clone(), 429, &format!("the session would hold more than {max} subscriptions")));
        }
        for t in &subtopics {
            s.subs.retain(|x| x.group != g || &x.pattern != t);
            s.subs.push(Sub { group: g, pattern: t.clone(), until });
        }
        let ack = reply(&cx.cid, &cx.rid.value, 201, None, json!({ "time": cx.time }));
        self.answer(cx.conn, &cx.rid.key, vec![ack]);
        // A new subscriber learns what it asked for that already happened: its session's
        // calls' states so far, in order (a client that subscribes after its call, as KONE's
        // examples do, still sees `being_allocated`, even when the car was fixed before its
        // subscription arrived), and the present state of the group's lifts. A renewed
        // pattern learns nothing again: it heard all of that as it happened (a client that
        // subscribes again on every event, as KONE's example client does, would otherwise
        // be answered with every state each time, without end).
        let subtopics = fresh;
        let states: Vec<(String, Value)> = self
            .calls
            .values()
            .filter(|c| c.session == cx.session && c.group == g)
            .flat_map(|c| c.states.iter().cloned())
            .collect();
        for (topic, data) in states {
            if subtopics.iter().any(|p| protocol::topic_matches(p, &topic)) {
                self.send(cx.conn, event(&topic, data));
            }
        }
        for lift in self.site.groups[g].clone() {
            let car = self.bank.car(lift);
            for (topic, data) in self.lift_frames(lift, &car, None) {
                if subtopics.iter().any(|p| protocol::topic_matches(p, &topic)) {
                    self.send(cx.conn, event(&topic, data));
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

    /// Sends `topic` to the connections subscribed to it on group `group`.
    fn publish(&mut self, group: usize, topic: &str, data: Value) {
        let now = self.bank.now();
        let text = event(topic, data);
        let targets: Vec<u64> = self
            .sessions
            .values()
            .filter_map(|s| {
                let c = s.conn?;
                s.subs
                    .iter()
                    .any(|x| x.group == group && x.until >= now && protocol::topic_matches(&x.pattern, topic))
                    .then_some(c)
            })
            .collect();
        for c in targets {
            self.send(c, text.clone());
        }
    }

    fn call_state(&mut self, id: u64, state: &str, extra: Value) {
        let Some(c) = self.calls.get(&id) else { return };
        let now = self.bank.now();
        let public = c.public;
        let mut data = json!({ "time": self.time(), "session_id": public, "state": state });
        if let Some(l) = c.lift {
            data["allocated_lift_deck"] = json!([self.site.lifts[l].2]);
        }
        if let (Some(o), Some(e)) = (data.as_object_mut(), extra.as_object()) {
            o.extend(e.clone());
        }
        let topic = format!("call_state/{public}/{state}");
        let text = event(&topic, data.clone());
        let (session, group) = (c.session.clone(), c.group);
        if let Some(c) = self.calls.get_mut(&id) {
            c.states.push((topic.clone(), data.clone()));
        }
        if let Some(s) = self.sessions.get_mut(&session) {
            s.log.push_back((now, text));
            while s.log.len() > LOG_FRAMES {
                s.log.pop_front();
            }
        }
        self.publish(group, &topic, data);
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
}

fn refusal(rid: Option<RequestId>, status: u16, message: &str) -> Refusal {
    Refusal { request_id: rid, status, message: message.to_string() }
}
