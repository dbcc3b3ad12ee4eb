//! The simulated bank's server: KONE's token endpoint and `/stream-v2` WebSocket (axum +
//! tokio) in front of a [`Service`]. The bank advances in real time, or `speed` times
//! faster, on a ticker; frames are handled in arrival order under one lock.
//!
//! Endpoints: `POST /api/v2/oauth2/token` (Basic client credentials, form body
//! `grant_type=client_credentials&scope=…`), `GET /api/v{1,2}/application/self/resources`
//! (Bearer, `application/inventory`), `GET /stream-v2?accessToken=…` (subprotocol
//! `koneapi`; a bad token is a plain 401), and `POST /sim/faults` (Basic client
//! credentials, body one fault as [`crate::parse_fault`] reads it), and `GET /sim/bank`
//! (Basic client credentials, a WebSocket): the [`crate::bridge`] by which a simulator
//! drives the cars of a [`crate::bridge::RemoteBank`].

use crate::bank::Bank;
use crate::error::{Error, Result};
use crate::fault::{Fault, parse_fault};
use crate::service::{Out, Service};
use crate::site::{Site, SiteOptions};
use axum::Router;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use futures_util::{SinkExt, StreamExt};
use serde_json::json;
use std::collections::{BTreeMap, HashMap};
use std::hash::{BuildHasher, Hasher, RandomState};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot};

/// How the server runs.
#[derive(Clone, Debug)]
pub struct ServerOptions {
    /// Site ids and limits.
    pub site: SiteOptions,
    /// Bank seconds per real second.
    pub speed: f64,
    /// Real seconds between bank steps.
    pub tick_s: f64,
    /// The bank is advanced only through [`Server::with`] (`service.advance(dt)`): a
    /// simulator's harness owns the clock; the ticker then only sends what is due.
    pub manual_clock: bool,
    /// The one client id the token endpoint accepts.
    pub client_id: String,
    /// Its secret.
    pub client_secret: String,
    /// HTTP limits (header-read timeout, connections at once).
    pub http: storey_net::Limits,
    /// Live tokens at once. Past it a new token replaces the oldest with no socket open
    /// (a hostile client minting tokens only evicts its own idle ones); when every token
    /// holds a socket, a token request is refused with 429.
    pub max_tokens: usize,
    /// Sockets one token may hold open at once; one more is refused with 429.
    pub max_sockets_per_token: usize,
}

impl Default for ServerOptions {
    fn default() -> Self {
        ServerOptions {
            site: SiteOptions::default(),
            speed: 1.0,
            tick_s: 0.05,
            manual_clock: false,
            client_id: "storey".into(),
            client_secret: random_token(),
            http: storey_net::Limits::default(),
            max_tokens: 256,
            max_sockets_per_token: 8,
        }
    }
}

impl ServerOptions {
    /// Checks the numbers.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, message: &str| Err(Error::Config { field: field.into(), message: message.into() });
        if !(self.speed.is_finite() && self.speed > 0.0 && self.speed <= 1000.0) {
            return bad("speed", "must be in (0, 1000]");
        }
        if !(self.tick_s.is_finite() && self.tick_s >= 0.001 && self.tick_s <= 1.0) {
            return bad("tick_s", "must be in [0.001, 1] s");
        }
        if self.client_id.is_empty() || self.client_id.contains(':') || self.client_secret.is_empty() {
            return bad("client_id", "id and secret must be non-empty and the id without `:`");
        }
        let s = &self.site;
        for (name, v) in [
            ("site.idle_timeout_s", s.idle_timeout_s),
            ("site.max_socket_s", s.max_socket_s),
            ("site.max_subscription_s", s.max_subscription_s),
            ("site.token_lifetime_s", s.token_lifetime_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, "must be a positive number of seconds");
            }
        }
        if s.max_frame_bytes < 256 || s.max_frames_per_s == 0 || s.area_step == 0 {
            return bad("site", "max_frame_bytes ≥ 256, max_frames_per_s ≥ 1 and area_step ≥ 1");
        }
        for (name, v) in [
            ("site.max_calls_per_session", s.max_calls_per_session),
            ("site.max_subscriptions_per_session", s.max_subscriptions_per_session),
            ("site.max_request_ids", s.max_request_ids),
            ("site.max_request_id_bytes", s.max_request_id_bytes),
            ("max_tokens", self.max_tokens),
            ("max_sockets_per_token", self.max_sockets_per_token),
        ] {
            if v == 0 {
                return bad(name, "must be at least 1");
            }
        }
        if !(s.queue_timeout_s.is_finite() && s.queue_timeout_s >= 0.0) {
            return bad("site.queue_timeout_s", "must be a number of seconds ≥ 0");
        }
        if let Err(e) = self.http.validate() {
            let (field, message) = e.split_once(": ").unwrap_or(("http", &e));
            return bad(&format!("http.{field}"), message);
        }
        Ok(())
    }
}

/// 128 random bits from the operating system, hex (tokens and the default secret).
fn random_token() -> String {
    format!("{:016x}{:016x}", random_u64(), random_u64())
}

/// 64 random bits from the operating system (tokens, call and session ids). Only if the OS
/// has none to give are they the standard library's per-process random hash keys.
fn random_u64() -> u64 {
    let mut b = [0u8; 8];
    if getrandom::fill(&mut b).is_err() {
        let mut h = RandomState::new().build_hasher();
        h.write_u64(u64::from_le_bytes(b));
        return h.finish();
    }
    u64::from_le_bytes(b)
}

/// Largest request body (bytes): a token request is a form with a few scopes, a fault one
/// line.
const BODY_BYTES: usize = 4096;
/// Scopes one token request may ask for.
const MAX_SCOPES: usize = 16;

/// Bank time from the wall clock: each tick's real elapsed time times the speed, cut into
/// steps of at most one nominal tick; a gap over 5 s (a stalled process) is cut to 5 s.
struct BankClock {
    last: Instant,
    step_s: f64,
    speed: f64,
}

impl BankClock {
    fn new(tick_s: f64, speed: f64) -> BankClock {
        BankClock { last: Instant::now(), step_s: tick_s * speed, speed }
    }

    /// The bank steps (seconds) to take at `now`.
    fn steps(&mut self, now: Instant) -> Vec<f64> {
        let real = now.saturating_duration_since(self.last).as_secs_f64().min(5.0);
        self.last = now;
        let mut left = real * self.speed;
        let mut out = Vec::new();
        while left > 1e-9 {
            let dt = left.min(self.step_s);
            out.push(dt);
            left -= dt;
        }
        out
    }
}

enum Msg {
    Text(String),
    Close(u16, String),
    Drop,
}

struct Token {
    scopes: Vec<String>,
    expires: Instant,
}

struct Inner<B: Bank> {
    service: Service<B>,
    conns: HashMap<u64, (mpsc::UnboundedSender<Msg>, String)>,
    tokens: BTreeMap<String, Token>,
}

impl<B: Bank> Inner<B> {
    /// Sockets open on `token`.
    fn sockets_of(&self, token: &str) -> usize {
        self.conns.values().filter(|(_, t)| t == token).count()
    }

    /// Carries out what the service asked for.
    fn flush(&mut self) {
        for out in self.service.take() {
            match out {
                Out::Frame { conn, text } => {
                    if let Some((tx, _)) = self.conns.get(&conn) {
                        let _ = tx.send(Msg::Text(text));
                    }
                }
                Out::Close { conn, code, reason } => {
                    if let Some((tx, _)) = self.conns.remove(&conn) {
                        let _ = tx.send(Msg::Close(code, reason));
                    }
                }
                Out::Drop { conn } => {
                    if let Some((tx, _)) = self.conns.remove(&conn) {
                        let _ = tx.send(Msg::Drop);
                    }
                }
                Out::ExpireTokens => {
                    let now = Instant::now();
                    for t in self.tokens.values_mut() {
                        t.expires = now;
                    }
                }
            }
        }
        self.expire();
    }

    /// Closes the sockets whose token has expired (4401, after a 401 error frame).
    fn expire(&mut self) {
        let now = Instant::now();
        let dead: Vec<u64> = self
            .conns
            .iter()
            .filter(|(_, (_, tok))| self.tokens.get(tok).is_none_or(|t| t.expires <= now))
            .map(|(&c, _)| c)
            .collect();
        for conn in dead {
            if let Some((tx, _)) = self.conns.remove(&conn) {
                let f = json!({ "type": "error", "statusCode": 401, "message": "token expired", "requestId": null });
                let _ = tx.send(Msg::Text(f.to_string()));
                let _ = tx.send(Msg::Close(4401, "token expired".into()));
            }
            self.service.close(conn);
        }
        self.tokens.retain(|_, t| t.expires > now - Duration::from_secs(60));
    }
}

struct Shared<B: Bank> {
    inner: Mutex<Inner<B>>,
    options: ServerOptions,
    /// A simulator drives the bank over `/sim/bank` (one at a time).
    bridged: AtomicBool,
}

impl<B: Bank> Shared<B> {
    fn lock(&self) -> MutexGuard<'_, Inner<B>> {
        // A panic while holding the lock would be a bug in the service; the state it
        // left is still the best there is.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// A running server.
pub struct Server<B: Bank + Send + 'static> {
    addr: SocketAddr,
    shared: Arc<Shared<B>>,
    stop: Option<oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<()>,
}

impl<B: Bank + Send + 'static> Server<B> {
    /// Binds `listen` (port 0 for an ephemeral one) and serves `bank`; must be called
    /// inside a tokio runtime.
    pub async fn start(bank: B, options: ServerOptions, listen: SocketAddr) -> Result<Server<B>> {
        options.validate()?;
        let epoch =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0);
        let mut service = Service::new(bank, options.site.clone(), epoch);
        service.set_id_source(random_u64);
        let shared = Arc::new(Shared {
            inner: Mutex::new(Inner { service, conns: HashMap::new(), tokens: BTreeMap::new() }),
            options,
            bridged: AtomicBool::new(false),
        });
        let listener = tokio::net::TcpListener::bind(listen)
            .await
            .map_err(|source| Error::Io { context: format!("binding {listen}"), source })?;
        let addr = listener.local_addr().map_err(|source| Error::Io { context: "local address".into(), source })?;
        let app = Router::new()
            .route("/api/v2/oauth2/token", post(token::<B>))
            .route("/api/v1/application/self/resources", get(resources::<B>))
            .route("/api/v2/application/self/resources", get(resources::<B>))
            .route("/stream-v2", get(stream::<B>))
            .route("/sim/faults", post(faults::<B>))
            .route("/sim/bank", get(bank_bridge::<B>))
            .layer(axum::extract::DefaultBodyLimit::max(BODY_BYTES));
        let app = storey_net::security_headers(app).with_state(shared.clone());
        let (stop, stopped) = oneshot::channel::<()>();
        let ticker = shared.clone();
        let limits = shared.options.http;
        let task = tokio::spawn(async move {
            let tick = ticker.options.tick_s;
            let speed = ticker.options.speed;
            let mut interval = tokio::time::interval(Duration::from_secs_f64(tick));
            interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            let serve = storey_net::serve(listener, app, limits, async {
                let _ = stopped.await;
            });
            let mut serve = std::pin::pin!(serve);
            // The bank follows the wall clock, not the ticks: a tick that came late (the
            // lock busy with a flood of frames) advances it by the time that passed, in
            // steps of at most one tick, so no client traffic slows the cars down.
            let mut clock = BankClock::new(tick, speed);
            loop {
                tokio::select! {
                    _ = &mut serve => break,
                    _ = interval.tick() => {
                        let mut g = ticker.lock();
                        if !ticker.options.manual_clock {
                            for dt in clock.steps(Instant::now()) {
                                g.service.advance(dt);
                            }
                        }
                        g.flush();
                    }
                }
            }
        });
        Ok(Server { addr, shared, stop: Some(stop), task })
    }

    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// `http://ip:port`, the base of every endpoint.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// The credentials the token endpoint accepts.
    pub fn credentials(&self) -> (String, String) {
        (self.shared.options.client_id.clone(), self.shared.options.client_secret.clone())
    }

    /// Injects a fault now.
    pub fn inject(&self, fault: Fault) {
        let mut g = self.shared.lock();
        g.service.inject(fault);
        g.flush();
    }

    /// Schedules a fault at bank time `at_s`; an unknown lift is an error.
    pub fn schedule(&self, at_s: f64, fault: Fault) -> std::result::Result<(), String> {
        self.shared.lock().service.schedule(at_s, fault)
    }

    /// Runs `f` on the service (its bank, its calls) under the lock.
    pub fn with<R>(&self, f: impl FnOnce(&mut Service<B>) -> R) -> R {
        let mut g = self.shared.lock();
        let r = f(&mut g.service);
        g.flush();
        r
    }

    /// Open sockets.
    pub fn connections(&self) -> usize {
        self.shared.lock().conns.len()
    }

    /// Stops serving and waits for the tasks.
    pub async fn shutdown(mut self) {
        {
            let mut g = self.shared.lock();
            let all: Vec<u64> = g.conns.keys().copied().collect();
            for c in all {
                if let Some((tx, _)) = g.conns.remove(&c) {
                    let _ = tx.send(Msg::Close(1001, "server shutting down".into()));
                }
            }
        }
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        let _ = (&mut self.task).await;
    }

    /// Runs until the process is stopped.
    pub async fn wait(self) {
        let _ = self.task.await;
    }
}

fn basic_auth(headers: &HeaderMap) -> Option<(String, String)> {
    let v = headers.get(header::AUTHORIZATION)?.to_str().ok()?;
    let b64 = v.strip_prefix("Basic ").or_else(|| v.strip_prefix("basic "))?;
    let raw = crate::b64::decode(b64.trim())?;
    let s = String::from_utf8(raw).ok()?;
    let (id, secret) = s.split_once(':')?;
    Some((id.to_string(), secret.to_string()))
}

/// Decodes `application/x-www-form-urlencoded`.
fn form(body: &str) -> HashMap<String, String> {
    let dec = |s: &str| -> String {
        let b = s.as_bytes();
        let mut out = Vec::with_capacity(b.len());
        let mut i = 0;
        while i < b.len() {
            match b[i] {
                b'+' => out.push(b' '),
                b'%' if i + 2 < b.len() => {
                    match u8::from_str_radix(std::str::from_utf8(&b[i + 1..i + 3]).unwrap_or("zz"), 16) {
                        Ok(v) => {
                            out.push(v);
                            i += 2;
                        }
                        Err(_) => out.push(b'%'),
                    }
                }
                c => out.push(c),
            }
            i += 1;
        }
        String::from_utf8_lossy(&out).into_owned()
    };
    body.split('&').filter_map(|kv| kv.split_once('=').map(|(k, v)| (dec(k), dec(v)))).collect()
}

fn json_error(status: StatusCode, error: &str, message: &str) -> Response {
    (status, axum::Json(json!({ "error": error, "message": message }))).into_response()
}

async fn token<B: Bank + Send + 'static>(
    State(s): State<Arc<Shared<B>>>,
    headers: HeaderMap,
    body: String,
) -> Response {
    let o = &s.options;
    match basic_auth(&headers) {
        Some((id, secret)) if id == o.client_id && secret == o.client_secret => {}
        Some(_) => return json_error(StatusCode::UNAUTHORIZED, "invalid_client", "unknown client id or wrong secret"),
        None => return json_error(StatusCode::UNAUTHORIZED, "invalid_client", "Basic client credentials required"),
    }
    let f = form(&body);
    if f.get("grant_type").map(String::as_str) != Some("client_credentials") {
        return json_error(StatusCode::BAD_REQUEST, "unsupported_grant_type", "grant_type must be client_credentials");
    }
    let b = &o.site.building;
    let requested: Vec<String> =
        f.get("scope").map(|s| s.split_whitespace().map(str::to_string).collect()).unwrap_or_default();
    if requested.len() > MAX_SCOPES {
        let why = format!("{} scopes requested, at most {MAX_SCOPES}", requested.len());
        return json_error(StatusCode::BAD_REQUEST, "invalid_scope", &why);
    }
    // Only scopes of this site: the building, or one of its groups by its own id string.
    let site = s.lock().service.site().clone();
    let group = |g: &str| site.group_index(g).is_some_and(|i| Site::group_id(i) == g);
    let grantable = |sc: &str| {
        let rest = ["callgiving/", "robotcall/"].iter().find_map(|p| sc.strip_prefix(p));
        sc == "application/inventory"
            || rest.is_some_and(|r| r == b || r.strip_prefix(&format!("group:{b}:")).is_some_and(group))
    };
    let (granted, refused): (Vec<String>, Vec<String>) = requested.into_iter().partition(|sc| grantable(sc));
    if granted.is_empty() {
        let why = if refused.is_empty() {
            "no scope requested".to_string()
        } else {
            // Named, but never echoed at length.
            let named: Vec<String> = refused.iter().map(|r| r.chars().take(64).collect()).collect();
            format!("cannot grant {} (not scopes of this site)", named.join(" "))
        };
        return json_error(StatusCode::BAD_REQUEST, "invalid_scope", &why);
    }
    let tok = random_token();
    let life = o.site.token_lifetime_s;
    {
        let mut g = s.lock();
        let now = Instant::now();
        g.tokens.retain(|_, t| t.expires > now);
        if g.tokens.len() >= o.max_tokens {
            // Full: the oldest token with no socket open goes (its client, if it comes back,
            // is told 401 and asks again); a token in use is never taken away.
            let in_use: std::collections::HashSet<&String> = g.conns.values().map(|(_, t)| t).collect();
            let idle = g.tokens.iter().filter(|(k, _)| !in_use.contains(k)).min_by_key(|(_, t)| t.expires);
            let Some(oldest) = idle.map(|(k, _)| k.clone()) else {
                drop(g);
                let why = format!("{} tokens hold sockets (the limit); reuse one", o.max_tokens);
                return json_error(StatusCode::TOO_MANY_REQUESTS, "too_many_tokens", &why);
            };
            g.tokens.remove(&oldest);
        }
        g.tokens.insert(tok.clone(), Token { scopes: granted.clone(), expires: now + Duration::from_secs_f64(life) });
    }
    axum::Json(json!({
        "access_token": tok, "token_type": "Bearer", "expires_in": life.round() as u64, "scope": granted.join(" "),
    }))
    .into_response()
}

fn bearer<B: Bank>(s: &Shared<B>, headers: &HeaderMap) -> Option<Vec<String>> {
    let v = headers.get(header::AUTHORIZATION)?.to_str().ok()?;
    let t = v.strip_prefix("Bearer ").unwrap_or(v);
    let g = s.lock();
    g.tokens.get(t).filter(|k| k.expires > Instant::now()).map(|k| k.scopes.clone())
}

async fn resources<B: Bank + Send + 'static>(State(s): State<Arc<Shared<B>>>, headers: HeaderMap) -> Response {
    match bearer(&s, &headers) {
        None => json_error(StatusCode::UNAUTHORIZED, "invalid_token", "missing, unknown or expired token"),
        Some(sc) if !sc.iter().any(|x| x == "application/inventory") => {
            json_error(StatusCode::FORBIDDEN, "insufficient_scope", "application/inventory scope required")
        }
        Some(_) => {
            let b = &s.options.site.building;
            let groups = s.lock().service.site().groups.len();
            let mut list = vec![format!("building:{b}")];
            list.extend((1..=groups).map(|g| format!("group:{b}:{g}")));
            axum::Json(json!(list)).into_response()
        }
    }
}

/// The test hooks' check: the request carries the server's client credentials (Basic).
fn client_credentials(o: &ServerOptions, headers: &HeaderMap) -> std::result::Result<(), Response> {
    match basic_auth(headers) {
        Some((id, secret)) if id == o.client_id && secret == o.client_secret => Ok(()),
        _ => Err(json_error(StatusCode::UNAUTHORIZED, "invalid_client", "Basic client credentials required")),
    }
}

async fn faults<B: Bank + Send + 'static>(
    State(s): State<Arc<Shared<B>>>,
    headers: HeaderMap,
    body: String,
) -> Response {
    if let Err(refused) = client_credentials(&s.options, &headers) {
        return refused;
    }
    let mut g = s.lock();
    match parse_fault(body.trim()).and_then(|(at, f)| g.service.schedule(at, f).map(|()| at)) {
        Ok(at) => {
            g.flush();
            (StatusCode::CREATED, axum::Json(json!({ "scheduled_at_s": at }))).into_response()
        }
        Err(e) => json_error(StatusCode::BAD_REQUEST, "bad_fault", &e),
    }
}

/// `GET /sim/bank`: a simulator's cars behind this server ([`crate::bridge`]).
async fn bank_bridge<B: Bank + Send + 'static>(
    State(s): State<Arc<Shared<B>>>,
    headers: HeaderMap,
    ws: WebSocketUpgrade,
) -> Response {
    if let Err(refused) = client_credentials(&s.options, &headers) {
        return refused;
    }
    if s.bridged.swap(true, Ordering::SeqCst) {
        return json_error(StatusCode::CONFLICT, "bridged", "another simulator drives this bank's cars");
    }
    ws.on_upgrade(move |socket| async move { run_bridge(socket, &s).await })
}

/// How long the bridge waits for the simulator's hello.
const BRIDGE_HELLO_S: u64 = 10;

/// Drives the bridge until it ends; lets the bank go (`bridged`) as it ends, and before it
/// tells a refused simulator why, so that the next one may connect at once.
async fn run_bridge<B: Bank + Send + 'static>(mut socket: WebSocket, s: &Shared<B>) {
    use crate::bridge::{Frame, layout_difference};
    let release = || s.bridged.store(false, Ordering::SeqCst);
    async fn say(socket: &mut WebSocket, f: &Frame) -> bool {
        let text = serde_json::to_string(f).unwrap_or_default();
        socket.send(Message::Text(text.into())).await.is_ok()
    }
    let refuse = |socket: WebSocket, message: String| {
        release();
        refuse_with(socket, message)
    };
    async fn refuse_with(mut socket: WebSocket, message: String) {
        let _ = say(&mut socket, &Frame::Error { message: message.clone() }).await;
        let reason: String = message.chars().take(100).collect();
        let _ = socket.send(Message::Close(Some(CloseFrame { code: 4400, reason: reason.into() }))).await;
    }
    let hello = tokio::time::timeout(Duration::from_secs(BRIDGE_HELLO_S), socket.next()).await;
    let layout = match hello {
        Ok(Some(Ok(Message::Text(t)))) => match serde_json::from_str::<Frame>(&t) {
            Ok(Frame::Hello { layout }) => layout,
            Ok(other) => return refuse(socket, format!("expected hello, got {other:?}")).await,
            Err(e) => return refuse(socket, format!("frame {t:?}: {e}")).await,
        },
        _ => return refuse(socket, format!("no hello within {BRIDGE_HELLO_S} s")).await,
    };
    let ours = s.lock().service.bank().layout();
    if let Some(d) = layout_difference(&ours, &layout) {
        return refuse(socket, format!("this server's cars are not the simulator's: {d}")).await;
    }
    if !say(&mut socket, &Frame::Ready).await {
        return release();
    }
    while let Some(Ok(m)) = socket.next().await {
        let t = match m {
            Message::Text(t) => t,
            Message::Close(_) => break,
            _ => continue,
        };
        let state = match serde_json::from_str::<Frame>(&t) {
            Ok(Frame::State(st)) => st,
            Ok(other) => return refuse(socket, format!("expected a state, got {other:?}")).await,
            Err(e) => return refuse(socket, format!("frame {t:?}: {e}")).await,
        };
        let reply = {
            let mut g = s.lock();
            let before = g.service.bank().now();
            let now = state.now;
            match g.service.bank_mut().feed(state) {
                Ok(()) => {
                    g.service.advance(now - before);
                    g.flush();
                    Ok(g.service.bank_mut().take_commands())
                }
                Err(e) => Err(e),
            }
        };
        match reply {
            Ok(commands) => {
                if !say(&mut socket, &Frame::Commands { commands }).await {
                    break;
                }
            }
            Err(e) => return refuse(socket, e).await,
        }
    }
    release();
}

async fn stream<B: Bank + Send + 'static>(
    State(s): State<Arc<Shared<B>>>,
    Query(q): Query<HashMap<String, String>>,
    ws: WebSocketUpgrade,
) -> Response {
    let Some(tok) = q.get("accessToken").cloned() else {
        return (StatusCode::UNAUTHORIZED, "accessToken missing").into_response();
    };
    let scopes = {
        let g = s.lock();
        match g.tokens.get(&tok) {
            Some(t) if t.expires > Instant::now() => t.scopes.clone(),
            Some(_) => return (StatusCode::UNAUTHORIZED, "token expired").into_response(),
            None => return (StatusCode::UNAUTHORIZED, "unknown token").into_response(),
        }
    };
    let max = s.options.max_sockets_per_token;
    if s.lock().sockets_of(&tok) >= max {
        let why = format!("the token holds {max} sockets (the limit)");
        return (StatusCode::TOO_MANY_REQUESTS, why).into_response();
    }
    let limit = s.options.site.max_frame_bytes;
    // Frames up to 4× the limit are read so that an oversize one gets a close with a
    // reason rather than a torn connection.
    ws.protocols(["koneapi"])
        .max_message_size(4 * limit)
        .max_frame_size(4 * limit)
        .on_upgrade(move |socket| run_socket(socket, s, tok, scopes))
}

async fn run_socket<B: Bank + Send + 'static>(socket: WebSocket, s: Arc<Shared<B>>, tok: String, scopes: Vec<String>) {
    let (mut sink, mut stream) = socket.split();
    let (tx, mut rx) = mpsc::unbounded_channel::<Msg>();
    let max = s.options.max_sockets_per_token;
    let opened = {
        let mut g = s.lock();
        // Counted again under the lock: sockets upgraded at once all passed the handshake's check.
        (g.sockets_of(&tok) < max).then(|| {
            let c = g.service.open_as(scopes, tok.clone());
            g.conns.insert(c, (tx.clone(), tok));
            c
        })
    };
    let Some(conn) = opened else {
        let reason = format!("the token holds {max} sockets (the limit)");
        let _ = sink.send(Message::Close(Some(CloseFrame { code: 1008, reason: reason.into() }))).await;
        return;
    };
    // The writer says whether it sent a close frame (then the peer gets a moment to read
    // it and answer before the connection goes).
    let mut writer = tokio::spawn(async move {
        while let Some(m) = rx.recv().await {
            match m {
                Msg::Text(t) => {
                    if sink.send(Message::Text(t.into())).await.is_err() {
                        return false;
                    }
                }
                Msg::Close(code, reason) => {
                    let _ = sink.send(Message::Close(Some(CloseFrame { code, reason: reason.into() }))).await;
                    return true;
                }
                // Both halves are dropped below: the TCP connection ends without a close frame.
                Msg::Drop => return false,
            }
        }
        false
    });
    let mut closed_by_writer: Option<bool> = None;
    let site = s.options.site.clone();
    let idle = Duration::from_secs_f64(site.idle_timeout_s);
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(site.max_socket_s);
    let (mut window, mut count) = (Instant::now(), 0u32);
    let close = |code: u16, reason: String| {
        let _ = tx.send(Msg::Close(code, reason));
    };
    loop {
        let next = tokio::select! {
            n = tokio::time::timeout(idle, stream.next()) => n,
            sent = &mut writer => {
                closed_by_writer = Some(sent.unwrap_or(false));
                break;
            }
            _ = tokio::time::sleep_until(deadline) => {
                close(1000, "maximum connection lifetime reached".into());
                break;
            }
        };
        let msg = match next {
            Err(_) => {
                close(1000, format!("idle for {} s", site.idle_timeout_s));
                break;
            }
            Ok(None) | Ok(Some(Err(_))) => break,
            Ok(Some(Ok(m))) => m,
        };
        if window.elapsed() >= Duration::from_secs(1) {
            (window, count) = (Instant::now(), 0);
        }
        count += 1;
        if count > site.max_frames_per_s {
            close(1008, format!("more than {} frames per second", site.max_frames_per_s));
            break;
        }
        let text = match msg {
            Message::Text(t) => t.to_string(),
            Message::Binary(_) => {
                let f = json!({ "type": "error", "statusCode": 400, "message": "binary frames are not accepted", "requestId": null });
                let _ = tx.send(Msg::Text(f.to_string()));
                continue;
            }
            Message::Close(_) => break,
            Message::Ping(_) | Message::Pong(_) => continue,
        };
        if text.len() > site.max_frame_bytes {
            close(1009, format!("frame of {} bytes exceeds {} bytes", text.len(), site.max_frame_bytes));
            break;
        }
        let mut g = s.lock();
        g.service.handle(conn, &text);
        g.flush();
    }
    {
        let mut g = s.lock();
        g.conns.remove(&conn);
        g.service.close(conn);
        g.flush();
    }
    drop(tx);
    let linger = match closed_by_writer {
        Some(sent) => sent,
        None => writer.await.unwrap_or(false),
    };
    if linger {
        // Read (and drop) what the peer still sends until its close or 1 s.
        let _ = tokio::time::timeout(Duration::from_secs(1), async {
            while let Some(Ok(m)) = stream.next().await {
                if matches!(m, Message::Close(_)) {
                    break;
                }
            }
        })
        .await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bank follows the wall clock whatever the ticks: a tick that came 1 s late (the
    /// lock busy with a client's flood) advances it by 1 s × speed, in steps of at most one
    /// tick's worth; a stall over 5 s counts as 5 s.
    #[test]
    fn the_bank_clock_follows_the_wall_clock_in_bounded_steps() {
        let mut c = BankClock::new(0.05, 10.0);
        let t0 = c.last;
        let steps = c.steps(t0 + Duration::from_secs(1));
        assert_eq!(steps.len(), 20);
        assert!(steps.iter().all(|&d| d <= 0.5 + 1e-12));
        assert!((steps.iter().sum::<f64>() - 10.0).abs() < 1e-9);
        let late = c.steps(t0 + Duration::from_secs(61));
        assert!((late.iter().sum::<f64>() - 50.0).abs() < 1e-9, "{}", late.iter().sum::<f64>());
        assert!(c.steps(t0 + Duration::from_secs(61)).is_empty());
    }

    #[test]
    fn forms_decode() {
        let f = form("grant_type=client_credentials&scope=callgiving%2Fgroup%3Astorey%3A1+application%2Finventory");
        assert_eq!(f["scope"], "callgiving/group:storey:1 application/inventory");
    }
}
