//! The center on the network (axum + tokio): the robot link at `/robot` (WebSocket), the
//! operator API under `/api` (Bearer operator token), recipient pages at `/r/<token>`,
//! the dashboard at `/dashboard` with live updates from `/events` (server-sent events),
//! and the outbox worker that hands notices to a [`Notifier`].

use crate::center::{Center, CenterError, Outcome, hash_token};
use crate::domain::{AuditEntry, Parcel, Recipient, RobotRecord, Tour};
use crate::link::{CenterMsg, Envelope, RobotMsg};
use crate::store::Change;
use crate::store::OutboxEntry;
use axum::Router;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use futures_util::{SinkExt, StreamExt};
use serde::Deserialize;
use serde_json::{Value, json};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;
use tokio::sync::{broadcast, mpsc, oneshot};

/// Hands a recipient notice to the outside world.
pub trait Notifier: Send + Sync {
    /// Delivers `body` (JSON: `to`, `text`, `link`, `parcel`); `Err` with why on failure.
    fn notify(&self, body: &str) -> Result<(), String>;
}

/// HTTP POST of the JSON notice to a URL (the shape an SMS gateway's webhook accepts).
pub struct Webhook {
    /// The URL.
    pub url: String,
}

impl Notifier for Webhook {
    fn notify(&self, body: &str) -> Result<(), String> {
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .timeout_global(Some(Duration::from_secs(5)))
            .http_status_as_error(false)
            .build()
            .into();
        let r = agent
            .post(&self.url)
            .header("Content-Type", "application/json")
            .send(body)
            .map_err(|e| format!("{}: {e}", self.url))?;
        match r.status().as_u16() {
            200..=299 => Ok(()),
            s => Err(format!("{}: HTTP {s}", self.url)),
        }
    }
}

/// Prints the notice on stdout (no gateway configured: an operator relays it).
pub struct PrintNotifier;

impl Notifier for PrintNotifier {
    fn notify(&self, body: &str) -> Result<(), String> {
        println!("notice: {body}");
        Ok(())
    }
}

fn now_s() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// A floor's plan for the dashboard: a PNG and where map coordinates land on it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FloorPlan {
    /// Floor name.
    pub name: String,
    /// The picture (PNG).
    #[serde(skip)]
    pub png: Vec<u8>,
    /// Pixel column of map x: `margin_px + (x - origin_m[0]) * px_per_m`.
    pub origin_m: [f64; 2],
    /// Scale (px per m).
    pub px_per_m: f64,
    /// Margin (px).
    pub margin_px: f64,
    /// Width (px).
    pub width_px: u32,
    /// Height (px); row of map y: `height_px - margin_px - (y - origin_m[1]) * px_per_m`.
    pub height_px: u32,
}

struct Shared {
    plans: Vec<FloorPlan>,
    center: Mutex<Center>,
    robots: Mutex<HashMap<String, RobotTx>>,
    events: broadcast::Sender<String>,
    /// SHA-256 of the operator token.
    operator: String,
    notifier: Arc<dyn Notifier>,
    clock: Clock,
}

/// Frames queued for one robot socket; a robot that stops reading until this many wait is
/// disconnected (it reconnects and is welcomed with its state again).
pub const ROBOT_QUEUE_FRAMES: usize = 1024;
/// Longest refusal message sent to a robot (characters): a refusal never echoes a frame.
const REFUSAL_CHARS: usize = 256;

/// Where a connected robot's frames go: a socket's bounded queue (when it fills, `overflow`
/// cuts the robot off) or an in-process robot's queue, which its owner drains.
#[derive(Clone)]
enum RobotTx {
    Socket { tx: mpsc::Sender<String>, overflow: Arc<tokio::sync::Notify> },
    Local(mpsc::UnboundedSender<String>),
}

impl RobotTx {
    fn send(&self, text: String) {
        match self {
            RobotTx::Socket { tx, overflow } => {
                if let Err(mpsc::error::TrySendError::Full(_)) = tx.try_send(text) {
                    overflow.notify_one();
                }
            }
            RobotTx::Local(tx) => {
                let _ = tx.send(text);
            }
        }
    }

    fn same(&self, other: &RobotTx) -> bool {
        match (self, other) {
            (RobotTx::Socket { tx: a, .. }, RobotTx::Socket { tx: b, .. }) => a.same_channel(b),
            (RobotTx::Local(a), RobotTx::Local(b)) => a.same_channel(b),
            _ => false,
        }
    }
}

/// The center's time: the system's, or one its owner sets (a simulation's).
#[derive(Clone, Debug, Default)]
pub enum Clock {
    /// Seconds since 1970; timeouts and notices handled every 250 ms.
    #[default]
    Wall,
    /// Seconds as last [`ManualClock::set`]; timeouts and notices only when the owner
    /// calls [`CenterServer::housekeeping`] (a simulated day stays deterministic).
    Manual(ManualClock),
}

/// A clock its owner sets.
#[derive(Clone, Debug, Default)]
pub struct ManualClock(Arc<std::sync::atomic::AtomicU64>);

impl ManualClock {
    /// Sets the time (s).
    pub fn set(&self, t: f64) {
        self.0.store(t.to_bits(), std::sync::atomic::Ordering::SeqCst);
    }
    /// The time (s).
    pub fn get(&self) -> f64 {
        f64::from_bits(self.0.load(std::sync::atomic::Ordering::SeqCst))
    }
}

impl Shared {
    fn center(&self) -> MutexGuard<'_, Center> {
        self.center.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn now(&self) -> f64 {
        match &self.clock {
            Clock::Wall => now_s(),
            Clock::Manual(c) => c.get(),
        }
    }

    /// Sends the outcome's messages to the robots connected, and tells the dashboards.
    fn deliver(&self, out: Outcome) {
        let robots = self.robots.lock().unwrap_or_else(|e| e.into_inner());
        for (r, m) in out.to_robots {
            if let (Some(tx), Ok(text)) = (robots.get(&r), serde_json::to_string(&m)) {
                tx.send(text);
            }
        }
        drop(robots);
        let _ = self.events.send("changed".into());
    }
}

/// A running center server.
pub struct CenterServer {
    addr: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<()>,
    shared: Arc<Shared>,
}

/// A robot's connection in process (see [`CenterServer::connect_local`]); dropping it
/// disconnects the robot.
pub struct LocalRobot {
    shared: Arc<Shared>,
    robot: Option<String>,
    tx: RobotTx,
    rx: mpsc::UnboundedReceiver<String>,
}

impl LocalRobot {
    /// Hands the center one frame; false once the center refused the hello (closed).
    pub fn send(&mut self, frame: &str) -> bool {
        let s = &self.shared;
        match &self.robot {
            None => match hello(s, frame) {
                Ok((robot, welcome)) => {
                    for t in welcome {
                        self.tx.send(t);
                    }
                    s.robots.lock().unwrap_or_else(|e| e.into_inner()).insert(robot.clone(), self.tx.clone());
                    self.robot = Some(robot);
                    true
                }
                Err(refused) => {
                    self.tx.send(refused);
                    false
                }
            },
            Some(robot) => {
                for t in robot_frame(s, robot, frame) {
                    self.tx.send(t);
                }
                true
            }
        }
    }

    /// What the center said since the last call, in order.
    pub fn receive(&mut self) -> Vec<String> {
        std::iter::from_fn(|| self.rx.try_recv().ok()).collect()
    }
}

impl Drop for LocalRobot {
    fn drop(&mut self) {
        if let Some(r) = &self.robot {
            let mut robots = self.shared.robots.lock().unwrap_or_else(|e| e.into_inner());
            if robots.get(r).is_some_and(|t| t.same(&self.tx)) {
                robots.remove(r);
            }
        }
    }
}

impl CenterServer {
    /// Binds `listen` and serves `center` to the operator whose token has the SHA-256
    /// `operator_token_sha256` ([`crate::center::hash_token`]); inside a tokio runtime.
    pub async fn start(
        center: Center,
        operator_token_sha256: &str,
        notifier: Arc<dyn Notifier>,
        plans: Vec<FloorPlan>,
        listen: SocketAddr,
    ) -> std::io::Result<CenterServer> {
        CenterServer::start_with_clock(center, operator_token_sha256, notifier, plans, listen, Clock::Wall).await
    }

    /// [`CenterServer::start`] on `clock`.
    pub async fn start_with_clock(
        mut center: Center,
        operator_token_sha256: &str,
        notifier: Arc<dyn Notifier>,
        plans: Vec<FloorPlan>,
        listen: SocketAddr,
        clock: Clock,
    ) -> std::io::Result<CenterServer> {
        let listener = tokio::net::TcpListener::bind(listen).await?;
        let addr = listener.local_addr()?;
        if center.options.public_url.is_empty() {
            center.options.public_url = format!("http://{addr}");
        }
        // Validated by `Center::new`; a value set on its public options since is checked here.
        let limits = storey_net::Limits {
            header_timeout: Duration::try_from_secs_f64(center.options.header_timeout_s)
                .unwrap_or(Duration::from_secs(10)),
            ..storey_net::Limits::default()
        };
        limits.validate().map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
        let (events, _) = broadcast::channel(256);
        let shared = Arc::new(Shared {
            plans,
            center: Mutex::new(center),
            robots: Mutex::new(HashMap::new()),
            events,
            operator: operator_token_sha256.to_string(),
            notifier,
            clock,
        });
        let app = Router::new()
            .route("/robot", get(robot_socket))
            .route("/api/recipients", get(list_recipients).post(add_recipient))
            .route("/api/parcels", get(list_parcels).post(add_parcel))
            .route("/api/parcels/import", post(import_csv))
            .route("/api/parcels/{id}/cancel", post(cancel_parcel))
            .route("/api/robots", get(list_robots).post(add_robot))
            .route("/api/tours", get(list_tours))
            .route("/api/audit", get(list_audit))
            .route("/api/outbox", get(list_outbox))
            .route("/r/{token}", get(recipient_page))
            .route("/r/{token}/here", post(recipient_here))
            .route("/r/{token}/absent", post(recipient_absent))
            .route("/dashboard", get(dashboard))
            .route("/events", get(event_stream))
            .route("/api/state", get(state_json))
            .route("/openapi.json", get(openapi))
            .route("/plans/{floor}", get(plan_png))
            .layer(DefaultBodyLimit::max(256 * 1024));
        let app = storey_net::security_headers(app).with_state(shared.clone());
        let (stop, stopped) = oneshot::channel::<()>();
        let worker = shared.clone();
        let manual = matches!(worker.clock, Clock::Manual(_));
        let task = tokio::spawn(async move {
            let serve = storey_net::serve(listener, app, limits, async {
                let _ = stopped.await;
            });
            let mut serve = std::pin::pin!(serve);
            let mut tick = tokio::time::interval(Duration::from_millis(250));
            loop {
                tokio::select! {
                    _ = &mut serve => break,
                    _ = tick.tick(), if !manual => {
                        let w = worker.clone();
                        // Timeouts, then the outbox (the notifier may block: off the runtime).
                        let _ = tokio::task::spawn_blocking(move || housekeeping(&w)).await;
                    }
                }
            }
        });
        Ok(CenterServer { addr, stop: Some(stop), task, shared })
    }

    /// Runs `f` on the center (an operator in process: recipients, parcels, robots), then
    /// tells the dashboards.
    pub fn with_center<R>(&self, f: impl FnOnce(&mut Center) -> R) -> R {
        let r = f(&mut self.shared.center());
        let _ = self.shared.events.send("changed".into());
        r
    }

    /// Absent timeouts, then the notices due, now (with a [`Clock::Manual`] this is the
    /// only time they are handled; blocking: the notifier is called here).
    pub fn housekeeping(&self) {
        housekeeping(&self.shared);
    }

    /// A robot connected in process: the frames it sends are handled as the `/robot`
    /// WebSocket handles them, synchronously (the first must be `hello`), and what the
    /// center says to it waits in [`LocalRobot::receive`].
    pub fn connect_local(&self) -> LocalRobot {
        let (tx, rx) = mpsc::unbounded_channel();
        LocalRobot { shared: self.shared.clone(), robot: None, tx: RobotTx::Local(tx), rx }
    }

    /// `http://ip:port`.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Stops serving.
    pub async fn shutdown(mut self) {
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

fn housekeeping(s: &Shared) {
    let now = s.now();
    let out = s.center().tick(now);
    if let Ok(out) = out
        && !out.to_robots.is_empty()
    {
        s.deliver(out);
    }
    let (attempts_max, backoff) = {
        let c = s.center();
        (i64::from(c.options.notify_attempts.max(1)), c.options.notify_backoff_s)
    };
    let due: Vec<(i64, String, i64)> = match s.center().store.outbox_due(now) {
        Ok(o) => o.into_iter().map(|m| (m.id, m.body, m.attempts)).collect(),
        Err(_) => return,
    };
    for (id, body, attempts) in due {
        let (state, error, next) = match s.notifier.notify(&body) {
            Ok(()) => ("sent", None, now),
            Err(e) if attempts + 1 >= attempts_max => ("failed", Some(e), now),
            // Backoff: b, 2b, 4b, … s.
            Err(e) => ("pending", Some(e), now + backoff * 2f64.powi(attempts.min(30) as i32)),
        };
        let c = Change::OutboxResult { id, state: state.into(), error, next_s: next };
        let _ = s.center().store.apply(None, &[c], now, "notifier");
        let _ = s.events.send("changed".into());
    }
}

/// An error reply.
#[derive(serde::Serialize, utoipa::ToSchema)]
struct Problem {
    /// What is wrong (naming the field).
    error: String,
}

/// The reply to a CSV import.
#[derive(serde::Serialize, utoipa::ToSchema)]
struct ImportReport {
    /// Parcels created.
    created: usize,
    /// Lines refused: `{line, error}`.
    errors: Vec<serde_json::Value>,
}

/// A cancelled parcel.
#[derive(serde::Serialize, utoipa::ToSchema)]
struct Cancelled {
    /// Parcel id.
    id: String,
    /// `cancelled`.
    state: String,
}

/// A registered robot and its token (shown once).
#[derive(serde::Serialize, utoipa::ToSchema)]
struct RobotToken {
    /// Robot id.
    id: String,
    /// Its token for the robot link.
    token: String,
}

struct OperatorAuth;

impl utoipa::Modify for OperatorAuth {
    fn modify(&self, api: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{Http, HttpAuthScheme, SecurityScheme};
        let c = api.components.get_or_insert_with(Default::default);
        c.add_security_scheme("operator", SecurityScheme::Http(Http::new(HttpAuthScheme::Bearer)));
    }
}

/// The operator API's OpenAPI 3 document, generated from the handlers above.
#[derive(utoipa::OpenApi)]
#[openapi(
    info(title = "storey control center", description = "Operator API of the storey control center."),
    paths(add_recipient, list_recipients, add_parcel, list_parcels, import_csv, cancel_parcel, add_robot, list_robots,
        list_tours, list_audit, list_outbox),
    modifiers(&OperatorAuth)
)]
pub struct ApiDoc;

async fn openapi() -> Response {
    axum::Json(<ApiDoc as utoipa::OpenApi>::openapi()).into_response()
}

fn problem(status: u16, message: &str) -> Response {
    let code = StatusCode::from_u16(status).unwrap_or(StatusCode::BAD_REQUEST);
    (code, axum::Json(Problem { error: message.to_string() })).into_response()
}

fn center_error(e: CenterError) -> Response {
    problem(e.status(), &e.to_string())
}

fn operator(s: &Shared, headers: &HeaderMap) -> Result<(), Response> {
    let ok = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .is_some_and(|t| constant_eq(&hash_token(t), &s.operator));
    if ok { Ok(()) } else { Err(problem(401, "operator bearer token required")) }
}

/// Comparison that takes as long whatever the first difference.
fn constant_eq(a: &str, b: &str) -> bool {
    a.len() == b.len() && a.bytes().zip(b.bytes()).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

fn json_body<T: serde::de::DeserializeOwned>(body: &str) -> Result<T, Response> {
    serde_json::from_str(body).map_err(|e| problem(400, &format!("body: {e}")))
}

fn listing<T: serde::Serialize>(r: Result<T, crate::store::StoreError>) -> Response {
    match r {
        Ok(v) => axum::Json(v).into_response(),
        Err(e) => center_error(e.into()),
    }
}

/// A recipient to create.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct NewRecipient {
    name: String,
    room: String,
    contact: String,
}

/// A parcel to register (it arrived at the station).
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct NewParcel {
    id: String,
    recipient: i64,
}

/// A robot to register.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct NewRobot {
    id: String,
}

/// Creates a recipient.
#[utoipa::path(post, path = "/api/recipients", request_body = NewRecipient, security(("operator" = [])),
    responses((status = 201, description = "Created", body = Recipient), (status = 400, description = "Bad input: the message names the field", body = Problem), (status = 401, description = "No operator token, or a wrong one", body = Problem)))]
async fn add_recipient(State(s): State<Arc<Shared>>, headers: HeaderMap, body: String) -> Response {
    if let Err(r) = operator(&s, &headers) {
        return r;
    }
    let n: NewRecipient = match json_body(&body) {
        Ok(n) => n,
        Err(r) => return r,
    };
    let r = s.center().add_recipient(&n.name, &n.room, &n.contact, s.now());
    match r {
        Ok(id) => {
            let _ = s.events.send("changed".into());
            let r = Recipient { id, name: n.name, room: n.room, contact: n.contact };
            (StatusCode::CREATED, axum::Json(r)).into_response()
        }
        Err(e) => center_error(e),
    }
}

/// Registers a parcel for a recipient (state `received`).
#[utoipa::path(post, path = "/api/parcels", request_body = NewParcel, security(("operator" = [])),
    responses((status = 201, description = "Created", body = Parcel), (status = 400, description = "Bad input: the message names the field", body = Problem), (status = 401, description = "No operator token, or a wrong one", body = Problem),
        (status = 404, description = "No such entity", body = Problem), (status = 409, description = "Conflicts with the current state", body = Problem)))]
async fn add_parcel(State(s): State<Arc<Shared>>, headers: HeaderMap, body: String) -> Response {
    if let Err(r) = operator(&s, &headers) {
        return r;
    }
    let n: NewParcel = match json_body(&body) {
        Ok(n) => n,
        Err(r) => return r,
    };
    let r = s.center().add_parcel(&n.id, n.recipient, s.now());
    match r {
        Ok(()) => {
            let _ = s.events.send("changed".into());
            let p = s.center().store.parcel(&n.id);
            match p {
                Ok(Some(p)) => (StatusCode::CREATED, axum::Json(p)).into_response(),
                _ => problem(500, "the parcel vanished"),
            }
        }
        Err(e) => center_error(e),
    }
}

/// CSV `parcel_id,name,room,contact` (a header line starting `parcel_id` is skipped): one
/// recipient per distinct (name, room, contact), one parcel per line; all or nothing per
/// line, the lines that failed reported with their numbers.
/// Imports parcels from CSV `parcel_id,name,room,contact`.
#[utoipa::path(post, path = "/api/parcels/import", request_body(content = String, content_type = "text/csv"), security(("operator" = [])),
    responses((status = 201, description = "Created", body = ImportReport), (status = 422, description = "Rows refused: the report says which and why", body = ImportReport), (status = 401, description = "No operator token, or a wrong one", body = Problem)))]
async fn import_csv(State(s): State<Arc<Shared>>, headers: HeaderMap, body: String) -> Response {
    if let Err(r) = operator(&s, &headers) {
        return r;
    }
    let now = s.now();
    let mut created = 0;
    let mut errors = Vec::new();
    let mut c = s.center();
    let mut known: HashMap<(String, String, String), i64> = match c.store.recipients() {
        Ok(rs) => rs.into_iter().map(|r| ((r.name, r.room, r.contact), r.id)).collect(),
        Err(e) => return center_error(e.into()),
    };
    for (i, line) in body.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || (i == 0 && line.starts_with("parcel_id")) {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let [id, name, room, contact] = f.as_slice() else {
            errors.push(json!({ "line": i + 1, "error": "expected 4 fields: parcel_id,name,room,contact" }));
            continue;
        };
        let key = (name.to_string(), room.to_string(), contact.to_string());
        let rid = match known.get(&key) {
            Some(&r) => Ok(r),
            None => c.add_recipient(name, room, contact, now),
        };
        match rid.and_then(|r| {
            known.insert(key, r);
            c.add_parcel(id, r, now)
        }) {
            Ok(()) => created += 1,
            Err(e) => errors.push(json!({ "line": i + 1, "error": e.to_string() })),
        }
    }
    drop(c);
    let _ = s.events.send("changed".into());
    let status = if errors.is_empty() { StatusCode::CREATED } else { StatusCode::UNPROCESSABLE_ENTITY };
    (status, axum::Json(ImportReport { created, errors })).into_response()
}

/// Cancels a parcel that has not left the station.
#[utoipa::path(post, path = "/api/parcels/{id}/cancel", params(("id" = String, Path, description = "parcel id")), security(("operator" = [])),
    responses((status = 200, description = "OK", body = Cancelled), (status = 401, description = "No operator token, or a wrong one", body = Problem), (status = 404, description = "No such entity", body = Problem), (status = 409, description = "Conflicts with the current state", body = Problem)))]
async fn cancel_parcel(State(s): State<Arc<Shared>>, headers: HeaderMap, Path(id): Path<String>) -> Response {
    if let Err(r) = operator(&s, &headers) {
        return r;
    }
    let r = s.center().cancel(&id, s.now());
    match r {
        Ok(()) => {
            let _ = s.events.send("changed".into());
            axum::Json(Cancelled { id, state: "cancelled".into() }).into_response()
        }
        Err(e) => center_error(e),
    }
}

/// Registers a robot; its token is in the reply, once.
#[utoipa::path(post, path = "/api/robots", request_body = NewRobot, security(("operator" = [])),
    responses((status = 201, description = "Created", body = RobotToken), (status = 400, description = "Bad input: the message names the field", body = Problem), (status = 401, description = "No operator token, or a wrong one", body = Problem), (status = 409, description = "Conflicts with the current state", body = Problem)))]
async fn add_robot(State(s): State<Arc<Shared>>, headers: HeaderMap, body: String) -> Response {
    if let Err(r) = operator(&s, &headers) {
        return r;
    }
    let n: NewRobot = match json_body(&body) {
        Ok(n) => n,
        Err(r) => return r,
    };
    let Some(token) = crate::random_token() else { return problem(500, "no OS randomness for a token") };
    let r = s.center().add_robot(&n.id, &token, s.now());
    match r {
        // The token is shown once; the center keeps only its hash.
        Ok(()) => (StatusCode::CREATED, axum::Json(RobotToken { id: n.id, token })).into_response(),
        Err(e) => center_error(e),
    }
}

macro_rules! list {
    ($name:ident, $what:ident, $path:literal, $ty:ty, $doc:literal) => {
        #[doc = $doc]
        #[utoipa::path(get, path = $path, security(("operator" = [])),
                                            responses((status = 200, description = "OK", body = [$ty]), (status = 401, description = "No operator token, or a wrong one", body = Problem)))]
        async fn $name(State(s): State<Arc<Shared>>, headers: HeaderMap) -> Response {
            if let Err(r) = operator(&s, &headers) {
                return r;
            }
            let r = s.center().store.$what();
            listing(r)
        }
    };
}

list!(list_recipients, recipients, "/api/recipients", Recipient, "Every recipient.");
list!(list_parcels, parcels, "/api/parcels", Parcel, "Every parcel.");
list!(list_robots, robots, "/api/robots", RobotRecord, "Every robot.");
list!(list_tours, tours, "/api/tours", Tour, "Every tour.");
/// The outbox of recipient notices, with the links' tokens redacted (only the recipient
/// may hold them).
#[utoipa::path(get, path = "/api/outbox", security(("operator" = [])),
    responses((status = 200, description = "OK", body = [OutboxEntry]),
              (status = 401, description = "No operator token, or a wrong one", body = Problem)))]
async fn list_outbox(State(s): State<Arc<Shared>>, headers: HeaderMap) -> Response {
    if let Err(r) = operator(&s, &headers) {
        return r;
    }
    let r = s.center().store.outbox();
    let redact = |mut o: OutboxEntry| {
        o.body = crate::store::redact_links(&o.body);
        o
    };
    listing(r.map(|v| v.into_iter().map(redact).collect::<Vec<_>>()))
}

/// The audit log after line `after`.
#[utoipa::path(get, path = "/api/audit", params(("after" = Option<i64>, Query, description = "last id seen")), security(("operator" = [])),
    responses((status = 200, description = "OK", body = [AuditEntry]), (status = 400, description = "Bad input: the message names the field", body = Problem), (status = 401, description = "No operator token, or a wrong one", body = Problem)))]
async fn list_audit(
    State(s): State<Arc<Shared>>,
    headers: HeaderMap,
    Query(q): Query<HashMap<String, String>>,
) -> Response {
    if let Err(r) = operator(&s, &headers) {
        return r;
    }
    let after = match q.get("after").map(|a| a.parse::<i64>()) {
        None => 0,
        Some(Ok(a)) => a,
        Some(Err(_)) => return problem(400, "after: an integer audit id"),
    };
    let r = s.center().store.audit(after);
    listing(r)
}

fn snapshot(s: &Shared) -> Value {
    let c = s.center();
    let st = &c.store;
    json!({
        "parcels": st.parcels().unwrap_or_default(),
        "robots": st.robots().unwrap_or_default(),
        "outbox": st.outbox().unwrap_or_default(),
        "audit": st.audit_tail(50).unwrap_or_default(),
        "plans": s.plans,
    })
}

/// The dashboard and its feeds accept the operator token as `?token=` (a browser's
/// EventSource cannot send headers).
fn operator_query(s: &Shared, q: &HashMap<String, String>) -> bool {
    q.get("token").is_some_and(|t| constant_eq(&hash_token(t), &s.operator))
}

async fn state_json(
    State(s): State<Arc<Shared>>,
    headers: HeaderMap,
    Query(q): Query<HashMap<String, String>>,
) -> Response {
    if operator(&s, &headers).is_err() && !operator_query(&s, &q) {
        return problem(401, "operator token required");
    }
    axum::Json(snapshot(&s)).into_response()
}

async fn event_stream(State(s): State<Arc<Shared>>, Query(q): Query<HashMap<String, String>>) -> Response {
    if !operator_query(&s, &q) {
        return problem(401, "operator token required (?token=)");
    }
    let rx = s.events.subscribe();
    let shared = s.clone();
    let stream = futures_util::stream::unfold((rx, shared, true), |(mut rx, shared, first)| async move {
        if !first {
            // Coalesce bursts: wait for a change, then take everything queued.
            if let Err(broadcast::error::RecvError::Closed) = rx.recv().await {
                return None;
            }
            while rx.try_recv().is_ok() {}
        }
        let data = snapshot(&shared).to_string();
        Some((Ok::<_, std::convert::Infallible>(SseEvent::default().event("state").data(data)), (rx, shared, false)))
    });
    Sse::new(stream).keep_alive(KeepAlive::default()).into_response()
}

async fn dashboard(State(s): State<Arc<Shared>>, Query(q): Query<HashMap<String, String>>) -> Response {
    if !operator_query(&s, &q) {
        return problem(401, "operator token required (?token=)");
    }
    Html(include_str!("dashboard.html")).into_response()
}

async fn plan_png(
    State(s): State<Arc<Shared>>,
    Path(floor): Path<String>,
    Query(q): Query<HashMap<String, String>>,
) -> Response {
    if !operator_query(&s, &q) {
        return problem(401, "operator token required (?token=)");
    }
    match s.plans.iter().find(|p| p.name == floor) {
        Some(p) => ([(header::CONTENT_TYPE, "image/png")], p.png.clone()).into_response(),
        None => problem(404, &format!("no plan of floor `{floor}`")),
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn valid_token(t: &str) -> bool {
    t.len() == 32 && t.bytes().all(|b| b.is_ascii_hexdigit())
}

async fn recipient_page(State(s): State<Arc<Shared>>, Path(token): Path<String>) -> Response {
    if !valid_token(&token) {
        return (StatusCode::NOT_FOUND, Html("<p>Unknown link.</p>")).into_response();
    }
    let r = s.center().link_state(&token, s.now());
    match r {
        Err(_) => (StatusCode::NOT_FOUND, Html("<p>Unknown link.</p>".to_string())).into_response(),
        Ok((parcel, usable)) => {
            let p = escape(&parcel);
            let body = if usable {
                format!(
                    "<h1>Your parcel {p} is at your door</h1>\
                     <form method=post action=\"/r/{token}/here\"><button id=here>I'm at the door</button></form>\
                     <form method=post action=\"/r/{token}/absent\"><button id=absent>Not here</button></form>"
                )
            } else {
                format!("<h1>Parcel {p}</h1><p id=done>This link has been used or has expired.</p>")
            };
            Html(format!("<!doctype html><meta charset=utf-8><meta name=viewport content=\"width=device-width\"><title>storey parcel</title>{body}")).into_response()
        }
    }
}

async fn answer(s: Arc<Shared>, token: String, here: bool) -> Response {
    if !valid_token(&token) {
        return (StatusCode::NOT_FOUND, Html("<p>Unknown link.</p>")).into_response();
    }
    let r = s.center().recipient_answer(&token, here, s.now());
    match r {
        Ok(out) => {
            s.deliver(out);
            let text = if here {
                "The robot opens its box: please take your parcel."
            } else {
                "Thank you: the parcel goes back to the station."
            };
            Html(format!("<!doctype html><meta charset=utf-8><title>storey parcel</title><p id=ok>{text}</p>"))
                .into_response()
        }
        Err(e) => {
            let code = StatusCode::from_u16(e.status()).unwrap_or(StatusCode::BAD_REQUEST);
            (code, Html(format!("<!doctype html><meta charset=utf-8><p id=refused>{}</p>", escape(&e.to_string()))))
                .into_response()
        }
    }
}

async fn recipient_here(State(s): State<Arc<Shared>>, Path(token): Path<String>) -> Response {
    answer(s, token, true).await
}

async fn recipient_absent(State(s): State<Arc<Shared>>, Path(token): Path<String>) -> Response {
    answer(s, token, false).await
}

async fn robot_socket(State(s): State<Arc<Shared>>, ws: WebSocketUpgrade) -> Response {
    ws.max_message_size(64 * 1024).on_upgrade(move |socket| run_robot(socket, s))
}

fn refusal(seq: u64, status: u16, message: &str) -> String {
    let message: String = message.chars().take(REFUSAL_CHARS).collect();
    serde_json::to_string(&CenterMsg::Refused { seq, status, message }).unwrap_or_default()
}

/// Checks a connection's first frame: the robot and what to tell it first, or the refusal.
fn hello(s: &Shared, first: &str) -> Result<(String, Vec<String>), String> {
    match serde_json::from_str::<Envelope>(first) {
        Ok(Envelope { robot, msg: RobotMsg::Hello { token }, .. }) => {
            if !s.center().robot_token_ok(&robot, &token).unwrap_or(false) {
                return Err(refusal(0, 401, "unknown robot or wrong token"));
            }
            let welcome = s.center().welcome(&robot).unwrap_or_default();
            Ok((robot, welcome.iter().filter_map(|m| serde_json::to_string(m).ok()).collect()))
        }
        _ => Err(refusal(0, 400, "the first message must be hello")),
    }
}

/// One frame of a connected robot: applied, its outcome delivered; the direct replies
/// (refusals) returned.
fn robot_frame(s: &Shared, robot: &str, text: &str) -> Vec<String> {
    match serde_json::from_str::<Envelope>(text) {
        Err(e) => vec![refusal(0, 400, &format!("message: {e}"))],
        Ok(env) if env.robot != robot => vec![refusal(env.seq, 403, "robot id differs from the hello")],
        Ok(env) => {
            let r = s.center().robot_message(&env, s.now());
            match r {
                Ok(out) => {
                    s.deliver(out);
                    Vec::new()
                }
                Err(e) => vec![refusal(env.seq, e.status(), &e.to_string())],
            }
        }
    }
}

async fn run_robot(socket: WebSocket, s: Arc<Shared>) {
    let (mut sink, mut stream) = socket.split();
    // Hello first, within 10 s.
    let hello_frame = tokio::time::timeout(Duration::from_secs(10), stream.next()).await;
    let Ok(Some(Ok(Message::Text(first)))) = hello_frame else { return };
    let (robot, welcome) = match hello(&s, &first) {
        Ok(h) => h,
        Err(refused) => {
            let _ = sink.send(Message::Text(refused.into())).await;
            return;
        }
    };
    let (tx, mut rx) = mpsc::channel::<String>(ROBOT_QUEUE_FRAMES);
    let overflow = Arc::new(tokio::sync::Notify::new());
    let me = RobotTx::Socket { tx, overflow: overflow.clone() };
    for t in welcome {
        me.send(t);
    }
    // A newer connection of the same robot replaces the older.
    s.robots.lock().unwrap_or_else(|e| e.into_inner()).insert(robot.clone(), me.clone());
    let mut writer = tokio::spawn(async move {
        while let Some(t) = rx.recv().await {
            if sink.send(Message::Text(t.into())).await.is_err() {
                break;
            }
        }
    });
    let mut cut_off = false;
    loop {
        let next = tokio::select! {
            n = tokio::time::timeout(Duration::from_secs(120), stream.next()) => n,
            // The robot stopped reading: its queue is full. Nothing more is queued for it.
            _ = overflow.notified() => {
                cut_off = true;
                break;
            }
        };
        let Ok(Some(Ok(m))) = next else { break };
        let text = match m {
            Message::Text(t) => t.to_string(),
            Message::Close(_) => break,
            _ => continue,
        };
        for t in robot_frame(&s, &robot, &text) {
            me.send(t);
        }
    }
    {
        let mut robots = s.robots.lock().unwrap_or_else(|e| e.into_inner());
        if robots.get(&robot).is_some_and(|t| t.same(&me)) {
            robots.remove(&robot);
        }
    }
    drop(me);
    if cut_off {
        // Its writer may be stuck on a socket the robot does not read: dropped with it.
        writer.abort();
    }
    let _ = (&mut writer).await;
}
