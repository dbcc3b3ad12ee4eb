//! The robot's elevator client: it fetches a token, opens the `/stream-v2` socket with the
//! `koneapi` subprotocol, creates a session, and then keeps it: pings within the idle
//! limit, re-subscribes before subscriptions lapse, fetches a new token before the old
//! one expires or when the server says it has, reconnects with exponential backoff and
//! resumes the session, resending unanswered requests with their request ids (the server
//! answers a repeat from its cache, so a call is never given twice). A request left
//! unanswered past its timeout is reported, never dropped silently.
//!
//! The [`Link`] runs all of it on its own thread; the robot's step only queues requests
//! ([`Link::send`]) and drains events ([`Link::poll`]), so it never blocks.

use crate::error::{Error, Result};
use crate::message::{CUT_SHORT_S, SUBSCRIPTION_S, typed_event};
pub use crate::message::{Event, LiftEvent, Request, encode};
use crate::protocol::{Incoming, read_incoming};
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, mpsc as std_mpsc};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::{self, Message};

/// How the client connects and how patient it is.
#[derive(Clone, Debug)]
pub struct ClientOptions {
    /// Base URL of the API (`http://127.0.0.1:8081`); the socket is `ws://…/stream-v2`.
    pub url: String,
    /// OAuth2 client id.
    pub client_id: String,
    /// OAuth2 client secret.
    pub client_secret: String,
    /// Building id without `building:`; `None`: the first from the resources endpoint.
    pub building: Option<String>,
    /// Group id (`"1"`).
    pub group: String,
    /// Scopes to ask for; empty: `callgiving/group:<building>:<group>`.
    pub scopes: Vec<String>,
    /// A request unanswered this long is reported as [`Event::Timeout`] (s).
    pub request_timeout_s: f64,
    /// A ping is sent after this long without sending anything (s; KONE closes at 60).
    pub ping_every_s: f64,
    /// Subscriptions are renewed this often (s; they last at most 300).
    pub resubscribe_every_s: f64,
    /// First reconnect delay (s), doubled per failure.
    pub backoff_initial_s: f64,
    /// Longest reconnect delay (s).
    pub backoff_max_s: f64,
    /// Consecutive failed connection attempts before the link gives up.
    pub max_attempts: u32,
}

impl ClientOptions {
    /// Options for `url` with these credentials and the defaults.
    pub fn new(url: &str, client_id: &str, client_secret: &str) -> ClientOptions {
        ClientOptions {
            url: url.trim_end_matches('/').to_string(),
            client_id: client_id.into(),
            client_secret: client_secret.into(),
            building: None,
            group: "1".into(),
            scopes: Vec::new(),
            request_timeout_s: 5.0,
            ping_every_s: 20.0,
            resubscribe_every_s: 240.0,
            backoff_initial_s: 0.1,
            backoff_max_s: 5.0,
            max_attempts: 10,
        }
    }

    fn validate(&self) -> Result<()> {
        let bad = |field: &str, message: &str| Err(Error::Config { field: field.into(), message: message.into() });
        if !(self.url.starts_with("http://") || self.url.starts_with("https://")) {
            return bad("url", "must start with http:// or https://");
        }
        if self.url.starts_with("https://") {
            return bad("url", "TLS is not built into this client yet: use http:// (a loopback bank or a TLS proxy)");
        }
        for (f, v) in [
            ("request_timeout_s", self.request_timeout_s),
            ("ping_every_s", self.ping_every_s),
            ("resubscribe_every_s", self.resubscribe_every_s),
            ("backoff_initial_s", self.backoff_initial_s),
            ("backoff_max_s", self.backoff_max_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(f, "must be a positive number of seconds");
            }
        }
        if self.client_id.is_empty() || self.client_id.contains(':') {
            return bad("client_id", "must be non-empty and without `:`");
        }
        Ok(())
    }
}

enum Cmd {
    /// A request, to the group given or the options' group.
    Send(u64, Option<String>, Request),
    Stop,
}

/// The robot's handle: requests in, events out, never blocking.
pub struct Link {
    cmd: mpsc::UnboundedSender<Cmd>,
    events: std_mpsc::Receiver<Event>,
    next: Arc<AtomicU64>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Link {
    /// Starts the link on its own thread; returns at once (the first events say whether
    /// it connected).
    pub fn connect(options: ClientOptions) -> Result<Link> {
        options.validate()?;
        let (cmd, rx) = mpsc::unbounded_channel();
        let (tx, events) = std_mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("storey-elevator-link".into())
            .spawn(move || {
                let rt = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
                    Ok(rt) => rt,
                    Err(e) => {
                        let _ = tx.send(Event::Failed { reason: format!("runtime: {e}") });
                        return;
                    }
                };
                rt.block_on(Worker::new(options, rx, tx).run());
            })
            .map_err(|source| Error::Io { context: "starting the elevator link thread".into(), source })?;
        Ok(Link { cmd, events, next: Arc::new(AtomicU64::new(1)), thread: Some(thread) })
    }

    /// Queues a request; returns its id (echoed in [`Event::Reply`] and the others).
    pub fn send(&self, request: Request) -> Result<u64> {
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        self.cmd.send(Cmd::Send(id, None, request)).map_err(|_| Error::Closed)?;
        Ok(id)
    }

    /// Queues a request under the caller's id `id` (a robot that numbers its own requests;
    /// ids must be unique per link and below 2⁴⁸, and not mixed with [`Link::send`]'s).
    pub fn send_as(&self, id: u64, request: Request) -> Result<()> {
        self.send_in(id, None, request)
    }

    /// [`Link::send_as`] to group `group` (`None`: [`ClientOptions::group`]): a robot that
    /// rides several banks names each request's group, as the robot's
    /// `Request::Elevator { group, .. }` does. The token's scopes must cover every group
    /// ([`ClientOptions::scopes`]); subscriptions are kept and renewed per group.
    pub fn send_in(&self, id: u64, group: Option<&str>, request: Request) -> Result<()> {
        if id >= INTERNAL {
            return Err(Error::Protocol(format!("request id {id} is not below 2^48")));
        }
        self.cmd.send(Cmd::Send(id, group.map(str::to_owned), request)).map_err(|_| Error::Closed)
    }

    /// Every event since the last poll.
    pub fn poll(&self) -> Vec<Event> {
        self.events.try_iter().collect()
    }

    /// The next event, waiting at most `timeout` (for command-line tools, not the robot).
    pub fn wait(&self, timeout: Duration) -> Option<Event> {
        self.events.recv_timeout(timeout).ok()
    }

    /// Closes the socket and stops the thread.
    pub fn close(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        let _ = self.cmd.send(Cmd::Stop);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Internal request ids (session, pings, renewals) live above this.
const INTERNAL: u64 = 1 << 48;

struct Pending {
    frame: String,
    deadline: Instant,
}

struct Token {
    value: String,
    expires: Instant,
}

enum End {
    Stop,
    Reconnect,
}

struct Worker {
    o: ClientOptions,
    rx: mpsc::UnboundedReceiver<Cmd>,
    tx: std_mpsc::Sender<Event>,
    token: Option<Token>,
    building: Option<String>,
    session: Option<String>,
    pending: BTreeMap<u64, Pending>,
    /// Subscribed topics by group, renewed until cut short.
    subs: BTreeMap<String, Vec<String>>,
    queued: Vec<(u64, Option<String>, Request)>,
    internal: u64,
}

impl Worker {
    fn new(o: ClientOptions, rx: mpsc::UnboundedReceiver<Cmd>, tx: std_mpsc::Sender<Event>) -> Worker {
        let building = o.building.clone();
        Worker {
            o,
            rx,
            tx,
            token: None,
            building,
            session: None,
            pending: BTreeMap::new(),
            subs: BTreeMap::new(),
            queued: Vec::new(),
            internal: INTERNAL,
        }
    }

    fn emit(&self, e: Event) {
        let _ = self.tx.send(e);
    }

    async fn run(mut self) {
        let mut failures = 0u32;
        loop {
            match self.session_once().await {
                Ok(End::Stop) => return,
                Ok(End::Reconnect) => failures = 0,
                Err(reason) => {
                    if let Some(r) = reason.strip_prefix("fatal: ") {
                        self.emit(Event::Failed { reason: r.to_string() });
                        return;
                    }
                    failures += 1;
                    self.emit(Event::Disconnected { reason });
                    if failures >= self.o.max_attempts {
                        self.emit(Event::Failed { reason: format!("{failures} connection attempts failed") });
                        return;
                    }
                }
            }
            let delay =
                (self.o.backoff_initial_s * 2f64.powi(failures.min(20) as i32 - 1).max(1.0)).min(self.o.backoff_max_s);
            // Commands keep arriving while we wait; a stop ends the link at once.
            let sleep = tokio::time::sleep(Duration::from_secs_f64(delay));
            tokio::pin!(sleep);
            loop {
                tokio::select! {
                    _ = &mut sleep => break,
                    c = self.rx.recv() => match c {
                        None | Some(Cmd::Stop) => return,
                        Some(Cmd::Send(id, g, r)) => self.queued.push((id, g, r)),
                    },
                }
            }
        }
    }

    fn frame(&self, id: u64, group: Option<&str>, r: &Request) -> String {
        let b = format!("building:{}", self.building.as_deref().unwrap_or_default());
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64());
        encode(id, r, &b, group.unwrap_or(&self.o.group), now.unwrap_or(0.0))
    }

    /// The frames that renew every group's subscriptions.
    fn renewals(&mut self) -> Vec<String> {
        let subs: Vec<(String, Vec<String>)> = self.subs.iter().map(|(g, t)| (g.clone(), t.clone())).collect();
        subs.into_iter()
            .map(|(g, subtopics)| {
                let id = self.next_internal();
                self.frame(id, Some(&g), &Request::Monitor { subtopics, duration_s: SUBSCRIPTION_S })
            })
            .collect()
    }

    fn next_internal(&mut self) -> u64 {
        self.internal += 1;
        self.internal
    }

    /// Blocking HTTP on the blocking pool: the token, and the building when not given.
    async fn fetch_token(&mut self) -> std::result::Result<(), String> {
        let o = self.o.clone();
        let building = self.building.clone();
        let r = tokio::task::spawn_blocking(move || fetch_token(&o, building)).await;
        match r {
            Ok(Ok((t, b))) => {
                self.token = Some(t);
                self.building = Some(b);
                Ok(())
            }
            Ok(Err(e)) => Err(e),
            Err(e) => Err(format!("token task: {e}")),
        }
    }

    /// One connection: connect, hold the session, return when it ends.
    async fn session_once(&mut self) -> std::result::Result<End, String> {
        if self.token.as_ref().is_none_or(|t| t.expires <= Instant::now() + Duration::from_secs(30)) {
            self.fetch_token().await?;
        }
        let token = self.token.as_ref().map(|t| t.value.clone()).unwrap_or_default();
        let ws_url =
            format!("ws{}/stream-v2?accessToken={token}", self.o.url.strip_prefix("http").unwrap_or(&self.o.url));
        let mut req = ws_url.into_client_request().map_err(|e| format!("fatal: url: {e}"))?;
        req.headers_mut().insert("Sec-WebSocket-Protocol", tungstenite::http::HeaderValue::from_static("koneapi"));
        let (ws, _) = match tokio_tungstenite::connect_async(req).await {
            Ok(x) => x,
            Err(tungstenite::Error::Http(resp)) => {
                let status = resp.status().as_u16();
                if status == 401 {
                    self.token = None;
                }
                return Err(format!("handshake refused: HTTP {status}"));
            }
            Err(e) => return Err(format!("connect: {e}")),
        };
        let (mut sink, mut stream) = ws.split();
        // The session first: create, or resume the one we hold.
        let sid = self.next_internal();
        let resumed = self.session.is_some();
        let first = match &self.session {
            Some(s) => {
                json!({ "type": "resume-session", "requestId": sid, "sessionId": s, "resendLatestStateUpToSeconds": 60 })
            }
            None => json!({ "type": "create-session", "requestId": sid }),
        };
        sink.send(Message::Text(first.to_string().into())).await.map_err(|e| format!("send: {e}"))?;
        let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(self.o.request_timeout_s);
        loop {
            let m =
                tokio::time::timeout_at(deadline, stream.next()).await.map_err(|_| "no session reply".to_string())?;
            let Some(Ok(Message::Text(t))) = m else {
                return Err("closed before the session reply".into());
            };
            match read_incoming(&t) {
                Some(Incoming::Reply { request_id, status, data, message }) if request_id == sid.to_string() => {
                    if status == 201 {
                        let s = data["sessionId"].as_str().unwrap_or_default().to_string();
                        self.session = Some(s.clone());
                        self.emit(Event::Connected { session_id: s, resumed });
                        break;
                    }
                    if resumed && status == 404 {
                        // The server forgot the session: its calls are gone; say so.
                        self.session = None;
                        return Err(format!("session lost: {}", message.unwrap_or_default()));
                    }
                    return Err(format!("session refused: {status} {}", message.unwrap_or_default()));
                }
                Some(other) => self.incoming(other),
                None => {}
            }
        }
        // Renew subscriptions, then resend what was not answered (same ids: idempotent).
        let mut out: Vec<String> = self.renewals();
        let now = Instant::now();
        for p in self.pending.values_mut() {
            out.push(p.frame.clone());
            p.deadline = p.deadline.max(now + Duration::from_secs_f64(self.o.request_timeout_s));
        }
        for (id, g, r) in std::mem::take(&mut self.queued) {
            out.push(self.track(id, g.as_deref(), &r));
        }
        for f in out {
            sink.send(Message::Text(f.into())).await.map_err(|e| format!("send: {e}"))?;
        }
        let mut last_sent = Instant::now();
        let mut last_sub = Instant::now();
        let mut tick = tokio::time::interval(Duration::from_millis(100));
        loop {
            tokio::select! {
                c = self.rx.recv() => match c {
                    None | Some(Cmd::Stop) => {
                        let _ = sink.send(Message::Close(None)).await;
                        return Ok(End::Stop);
                    }
                    Some(Cmd::Send(id, g, r)) => {
                        let f = self.track(id, g.as_deref(), &r);
                        sink.send(Message::Text(f.into())).await.map_err(|e| format!("send: {e}"))?;
                        last_sent = Instant::now();
                    }
                },
                m = stream.next() => match m {
                    Some(Ok(Message::Text(t))) => {
                        if let Some(i) = read_incoming(&t) {
                            if let Incoming::Reply { status: 401, .. } = &i {
                                self.token = None;
                                self.emit(Event::TokenExpired);
                            }
                            self.incoming(i);
                        }
                    }
                    Some(Ok(Message::Close(frame))) => {
                        let (code, why) = frame.map(|f| (u16::from(f.code), f.reason.to_string())).unwrap_or((1005, String::new()));
                        if code == 4401 {
                            self.token = None;
                        }
                        self.emit(Event::Disconnected { reason: format!("closed by the server: {code} {why}") });
                        return Ok(End::Reconnect);
                    }
                    Some(Ok(_)) => {}
                    Some(Err(e)) => {
                        self.emit(Event::Disconnected { reason: format!("socket: {e}") });
                        return Ok(End::Reconnect);
                    }
                    None => {
                        self.emit(Event::Disconnected { reason: "connection dropped".into() });
                        return Ok(End::Reconnect);
                    }
                },
                _ = tick.tick() => {
                    let now = Instant::now();
                    let late: Vec<u64> = self.pending.iter().filter(|(_, p)| p.deadline <= now).map(|(&i, _)| i).collect();
                    for id in late {
                        self.pending.remove(&id);
                        self.emit(Event::Timeout { request_id: id });
                    }
                    let mut extra = Vec::new();
                    if !self.subs.is_empty() && last_sub.elapsed().as_secs_f64() >= self.o.resubscribe_every_s {
                        extra.extend(self.renewals());
                        last_sub = now;
                    }
                    if last_sent.elapsed().as_secs_f64() >= self.o.ping_every_s {
                        let id = self.next_internal();
                        extra.push(self.frame(id, None, &Request::Ping));
                    }
                    if self.token.as_ref().is_some_and(|t| t.expires <= now + Duration::from_secs(30)) {
                        // Reconnect with a fresh token before this one runs out.
                        let _ = sink.send(Message::Close(None)).await;
                        return Ok(End::Reconnect);
                    }
                    for f in extra {
                        sink.send(Message::Text(f.into())).await.map_err(|e| format!("send: {e}"))?;
                        last_sent = now;
                    }
                }
            }
        }
    }

    /// Frames `r`, remembers it until answered, and keeps subscriptions for renewal (a
    /// subscription cut short is dropped from them).
    fn track(&mut self, id: u64, group: Option<&str>, r: &Request) -> String {
        if let Request::Monitor { subtopics, duration_s } = r {
            let g = group.unwrap_or(&self.o.group).to_owned();
            let kept = self.subs.entry(g.clone()).or_default();
            if *duration_s <= CUT_SHORT_S {
                kept.retain(|t| !subtopics.contains(t));
            } else {
                for t in subtopics {
                    if !kept.contains(t) {
                        kept.push(t.clone());
                    }
                }
            }
            if kept.is_empty() {
                self.subs.remove(&g);
            }
        }
        let frame = self.frame(id, group, r);
        let deadline = Instant::now() + Duration::from_secs_f64(self.o.request_timeout_s);
        self.pending.insert(id, Pending { frame: frame.clone(), deadline });
        frame
    }

    fn incoming(&mut self, i: Incoming) {
        match i {
            Incoming::Reply { request_id, status, message, data } => {
                let Ok(id) = request_id.parse::<u64>() else { return };
                if id >= INTERNAL {
                    if status >= 300 {
                        self.emit(Event::Refused { request_id: id, status, message: message.unwrap_or_default() });
                    }
                    return;
                }
                // An ack of a request that has a result frame to come stays pending.
                let has_result = self
                    .pending
                    .get(&id)
                    .is_some_and(|p| p.frame.contains("\"common-api\"") || p.frame.contains("\"callType\":\"action\""));
                if status >= 300 {
                    self.pending.remove(&id);
                    self.emit(Event::Refused { request_id: id, status, message: message.unwrap_or_default() });
                } else {
                    if !has_result {
                        self.pending.remove(&id);
                    }
                    self.emit(Event::Reply { request_id: id, status, call_type: None, data });
                }
            }
            Incoming::Result { call_type, request_id, data } => {
                let Ok(id) = request_id.parse::<u64>() else { return };
                if id >= INTERNAL {
                    return;
                }
                self.pending.remove(&id);
                self.emit(Event::Reply { request_id: id, status: 201, call_type: Some(call_type), data });
            }
            Incoming::Event { subtopic, data } => {
                if let Some(e) = typed_event(&subtopic, &data) {
                    self.emit(e);
                }
            }
        }
    }
}

/// POSTs the client-credentials exchange (and asks for the building when unknown).
fn fetch_token(o: &ClientOptions, building: Option<String>) -> std::result::Result<(Token, String), String> {
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .timeout_global(Some(Duration::from_secs_f64(o.request_timeout_s)))
        .http_status_as_error(false)
        .build()
        .into();
    let basic = basic_auth(&o.client_id, &o.client_secret);
    let post = |scope: &str| -> std::result::Result<Value, String> {
        let body = format!("grant_type=client_credentials&scope={}", form_encode(scope));
        let mut resp = agent
            .post(&format!("{}/api/v2/oauth2/token", o.url))
            .header("Authorization", &basic)
            .header("Content-Type", "application/x-www-form-urlencoded")
            .send(body.as_str())
            .map_err(|e| format!("token endpoint: {e}"))?;
        let status = resp.status().as_u16();
        let text = resp.body_mut().read_to_string().map_err(|e| format!("token reply: {e}"))?;
        let v: Value = serde_json::from_str(&text).unwrap_or(Value::Null);
        match status {
            200 | 201 => Ok(v),
            400 | 401 | 403 => {
                Err(format!("fatal: token refused: HTTP {status}: {}", v["message"].as_str().unwrap_or(&text)))
            }
            _ => Err(format!("token endpoint: HTTP {status}")),
        }
    };
    let building = match building {
        Some(b) => b,
        None => {
            let v = post("application/inventory")?;
            let tok = v["access_token"].as_str().unwrap_or_default();
            let mut resp = agent
                .get(&format!("{}/api/v2/application/self/resources", o.url))
                .header("Authorization", &format!("Bearer {tok}"))
                .call()
                .map_err(|e| format!("resources: {e}"))?;
            let text = resp.body_mut().read_to_string().map_err(|e| format!("resources: {e}"))?;
            let list: Vec<String> =
                serde_json::from_str(&text).map_err(|_| format!("resources: not a list: {text}"))?;
            list.iter()
                .find_map(|r| r.strip_prefix("building:").map(str::to_string))
                .ok_or_else(|| "fatal: the application has no building".to_string())?
        }
    };
    let scopes = if o.scopes.is_empty() { crate::Site::call_scope(&building, &o.group) } else { o.scopes.join(" ") };
    let v = post(&scopes)?;
    let value = v["access_token"].as_str().ok_or("token reply without access_token")?.to_string();
    let life = v["expires_in"].as_f64().unwrap_or(3600.0).max(1.0);
    Ok((Token { value, expires: Instant::now() + Duration::from_secs_f64(life) }, building))
}

/// The `Authorization` header value of HTTP Basic credentials.
pub fn basic_auth(id: &str, secret: &str) -> String {
    format!("Basic {}", crate::b64::encode(format!("{id}:{secret}").as_bytes()))
}

/// `application/x-www-form-urlencoded` for a value.
fn form_encode(s: &str) -> String {
    let mut out = String::new();
    for b in s.bytes() {
        match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'*' => out.push(b as char),
            b' ' => out.push('+'),
            _ => out.push_str(&format!("%{b:02X}")),
        }
    }
    out
}
