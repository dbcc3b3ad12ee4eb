//! Soak: the elevator server and the control center, each on loopback, serving good
//! clients while a hostile client runs every attack of issue 48 against them, for a bounded
//! time. Prints the good clients' success and p50/p99 latency, what the hostile client was
//! told, and the process's resident memory after the warm-up and at its highest. A
//! benchmark, not a test: `cargo bench -p storey --bench soak` (`STOREY_SOAK_S`, default 120
//! s of attack; the whole run stops by itself within that plus 60 s).
//!
//! - Elevator: 50 robots' `Link`s (the robot's own client) each ride twice between random
//!   floors of building B at 20× speed and ping between rides (the latency is a ping's
//!   round trip). The hostile client mints tokens, opens sockets past its limit, floods
//!   calls past the per-session limit, cancels and resumes guessed ids, sends 60 kB request
//!   ids, subscribes again on every event, and holds 200 half-open HTTP connections.
//! - Center: 50 scripted robots (`storey center demo-robot`, separate processes) each carry
//!   4 parcels, recipients answer their links; an operator polls `/api/parcels` (its latency
//!   is measured). The hostile client connects a robot that never reads and floods refused
//!   frames, sends a sequence number past 2^63 − 1, says hello with wrong tokens, and holds
//!   200 half-open HTTP connections.

use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use storey_center::center::{AsGiven, Center, CenterOptions};
use storey_center::server::{CenterServer, Notifier};
use storey_center::store::{SqliteStore, Store};
use storey_elevator::SiteOptions;
use storey_elevator::client::{ClientOptions, Event, Link, Request, basic_auth};
use storey_elevator::ride::{RideOptions, ride};
use storey_elevator::server::{Server, ServerOptions};
use storey_sim::{BuildingSpec, Sim};
use tokio_tungstenite::tungstenite::{Message, client::IntoClientRequest};

const ROBOTS: usize = 50;
const PARCELS_PER_ROBOT: usize = 4;
const OPERATOR: &str = "operator-token-soak";

fn resident_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let kb = status.lines().find_map(|l| l.strip_prefix("VmRSS:")).and_then(|v| v.split_whitespace().next());
    kb.and_then(|k| k.parse::<f64>().ok()).map_or(f64::NAN, |k| k / 1024.0)
}

fn quantile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(((v.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(f64::NAN)
}

/// What the hostile client was answered, by kind.
#[derive(Default)]
struct Told(Mutex<std::collections::BTreeMap<String, usize>>);

impl Told {
    fn add(&self, what: impl Into<String>) {
        *self.0.lock().unwrap().entry(what.into()).or_default() += 1;
    }
}

/// One good elevator client: two rides and pings; (rides served, ping round trips in ms).
fn elevator_robot(url: String, i: usize) -> (usize, Vec<f64>) {
    let mut o = ClientOptions::new(&url, "soak", "s3");
    o.request_timeout_s = 10.0;
    let Ok(link) = Link::connect(o) else { return (0, Vec::new()) };
    let (mut served, mut pings) = (0, Vec::new());
    for k in 0..2 {
        for _ in 0..5 {
            let t0 = Instant::now();
            let Ok(id) = link.send(Request::Ping) else { continue };
            let end = t0 + Duration::from_secs(10);
            while Instant::now() < end {
                match link.wait(Duration::from_millis(50)) {
                    Some(Event::Reply { request_id, call_type: Some(_), .. }) if request_id == id => {
                        pings.push(t0.elapsed().as_secs_f64() * 1e3);
                        break;
                    }
                    _ => {}
                }
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let from = 1 + (i * 3 + k * 5) % 8;
        let to = 1 + (from + 2 + i % 5) % 8;
        let options = RideOptions { hold_s: 2.0, timeout_s: 240.0 };
        if ride(&link, &from.to_string(), &to.to_string(), &options, |_| {}).is_ok_and(|r| r.served) {
            served += 1;
        }
    }
    link.close();
    (served, pings)
}

async fn token(url: &str, scope: &str) -> (u16, String) {
    let (u, scope) = (url.to_string(), scope.to_string());
    tokio::task::spawn_blocking(move || {
        let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
        let r = agent
            .post(&format!("{u}/api/v2/oauth2/token"))
            .header("Authorization", &basic_auth("soak", "s3"))
            .header("Content-Type", "application/x-www-form-urlencoded")
            .send(format!("grant_type=client_credentials&scope={}", scope.replace('/', "%2F").replace(':', "%3A")));
        match r {
            Ok(mut r) => {
                let status = r.status().as_u16();
                let v: Value =
                    serde_json::from_str(&r.body_mut().read_to_string().unwrap_or_default()).unwrap_or_default();
                (status, v["access_token"].as_str().unwrap_or_default().to_string())
            }
            Err(_) => (0, String::new()),
        }
    })
    .await
    .unwrap_or((0, String::new()))
}

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn socket(url: &str, tok: &str) -> Result<Ws, u16> {
    let ws_url = format!("ws{}/stream-v2?accessToken={tok}", url.strip_prefix("http").unwrap_or(url));
    let mut req = ws_url.into_client_request().map_err(|_| 0u16)?;
    req.headers_mut().insert("Sec-WebSocket-Protocol", "koneapi".parse().unwrap());
    match tokio_tungstenite::connect_async(req).await {
        Ok((ws, _)) => Ok(ws),
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => Err(r.status().as_u16()),
        Err(_) => Err(0),
    }
}

/// Reads what a socket has for up to `ms`; the status codes and close codes seen.
async fn drain(ws: &mut Ws, ms: u64, told: &Told, what: &str) {
    let end = tokio::time::Instant::now() + Duration::from_millis(ms);
    while let Ok(Some(m)) = tokio::time::timeout_at(end, ws.next()).await {
        match m {
            Ok(Message::Text(t)) => {
                let v: Value = serde_json::from_str(&t).unwrap_or_default();
                if let Some(s) = v["statusCode"].as_u64().filter(|&s| s != 201) {
                    told.add(format!("elevator {what}: {s}"));
                }
            }
            Ok(Message::Close(f)) => {
                told.add(format!("elevator {what}: close {}", f.map_or(0, |f| u16::from(f.code))));
                return;
            }
            Ok(_) => {}
            Err(_) => return,
        }
    }
}

/// One round of every attack on the elevator server.
async fn attack_elevator(url: &str, addr: std::net::SocketAddr, told: &Told, held: &mut Vec<tokio::net::TcpStream>) {
    let group = "callgiving/group:storey:1";
    // Tokens: past the limit only idle ones are replaced; odd scopes are refused.
    for _ in 0..20 {
        let (s, _) = token(url, group).await;
        told.add(format!("elevator token: {s}"));
    }
    for bad in ["callgiving/group:storey:9", "callgiving/group:storey:<script>"] {
        told.add(format!("elevator odd scope: {}", token(url, bad).await.0));
    }
    let (_, tok) = token(url, group).await;
    // Sockets past the per-token limit.
    let mut socks = Vec::new();
    for _ in 0..10 {
        match socket(url, &tok).await {
            Ok(ws) => socks.push(ws),
            Err(s) => told.add(format!("elevator socket past the limit: {s}")),
        }
    }
    let Some(ws) = socks.first_mut() else { return };
    let call = |rid: u64| {
        json!({"type":"lift-call-api-v2","buildingId":"building:storey","groupId":"1","callType":"action",
            "payload":{"request_id":rid,"area":1000,"time":"2026-12-17T00:00:00Z","terminal":1,
            "call":{"action":2,"destination":8000}}})
    };
    // Calls past the per-session limit, guessed cancels and resumes, huge request ids.
    for rid in 0..12u64 {
        let _ = ws.send(Message::Text(call(1_000 + rid).to_string().into())).await;
    }
    for guess in 1..40u64 {
        let del = json!({"type":"lift-call-api-v2","requestId":format!("d{guess}"),"buildingId":"building:storey",
            "groupId":"1","callType":"delete","payload":{"session_id":guess}});
        let _ = ws.send(Message::Text(del.to_string().into())).await;
    }
    for guess in 1..10u64 {
        let res =
            json!({"type":"resume-session","requestId":format!("r{guess}"),"sessionId":format!("session-{guess}")});
        let _ = ws.send(Message::Text(res.to_string().into())).await;
    }
    let big = json!({"type":"common-api","requestId":"x".repeat(60_000),"buildingId":"building:storey",
        "groupId":"1","callType":"ping"});
    let _ = ws.send(Message::Text(big.to_string().into())).await;
    drain(ws, 500, told, "flood").await;
    // A client subscribing again on every event of its call.
    if let Some(ws) = socks.get_mut(1) {
        let _ = ws.send(Message::Text(call(9).to_string().into())).await;
        let end = tokio::time::Instant::now() + Duration::from_secs(3);
        let (mut n, mut last) = (0, String::from("none"));
        while let Ok(Some(Ok(Message::Text(t)))) = tokio::time::timeout_at(end, ws.next()).await {
            let v: Value = serde_json::from_str(&t).unwrap_or_default();
            if let Some(st) = v["data"]["state"].as_str() {
                last = st.to_string();
            }
            if let Some(sid) = v["data"]["session_id"].as_u64() {
                n += 1;
                let m = json!({"type":"site-monitoring","requestId":format!("m{n}"),"buildingId":"building:storey",
                    "groupId":"1","callType":"monitor","payload":{"sub":"k","duration":300,
                    "subtopics":[format!("call_state/{sid}/+")]}});
                let _ = ws.send(Message::Text(m.to_string().into())).await;
            }
        }
        told.add(format!("elevator resubscriber: {} subscriptions in 3 s, its call {last}", n.min(100)));
    }
    // Half-open HTTP connections, topped up to 200.
    held.retain(|s| s.peer_addr().is_ok());
    let more = 200usize.saturating_sub(held.len());
    if let Ok(h) = storey_net::probe::half_open(addr, more, b"GET /stream-v2 HTTP/1.1\r\nhost: x\r\n").await {
        held.extend(h);
    }
}

/// Recipients answer each notice's link as it arrives.
struct Recipients(Mutex<std::sync::mpsc::Sender<String>>);

impl Notifier for Recipients {
    fn notify(&self, body: &str) -> Result<(), String> {
        let v: Value = serde_json::from_str(body).map_err(|e| e.to_string())?;
        let link = v["link"].as_str().ok_or("no link")?.to_string();
        self.0.lock().map_err(|_| "poisoned")?.send(link).map_err(|e| e.to_string())
    }
}

/// One round of every attack on the center.
async fn attack_center(url: &str, addr: std::net::SocketAddr, told: &Told, held: &mut Vec<tokio::net::TcpStream>) {
    let ws_url = format!("ws{}/robot", url.strip_prefix("http").unwrap_or(url));
    // Wrong tokens.
    for i in 0..10 {
        if let Ok((mut ws, _)) = tokio_tungstenite::connect_async(&ws_url).await {
            let hello = format!(r#"{{"robot":"r{i}","seq":0,"type":"hello","token":"guess-{i}"}}"#);
            let _ = ws.send(Message::Text(hello.into())).await;
            if let Ok(Some(Ok(Message::Text(t)))) = tokio::time::timeout(Duration::from_secs(2), ws.next()).await {
                let v: Value = serde_json::from_str(&t).unwrap_or_default();
                told.add(format!("center wrong token: {}", v["status"]));
            }
        }
    }
    // The hostile robot (its own id and token): a seq past 2^63 − 1, then a flood it never reads.
    if let Ok((mut ws, _)) = tokio_tungstenite::connect_async(&ws_url).await {
        let _ = ws.send(Message::Text(r#"{"robot":"evil","seq":0,"type":"hello","token":"evil-token"}"#.into())).await;
        let _ = ws.send(Message::Text(r#"{"robot":"evil","seq":9223372036854775808,"type":"departure"}"#.into())).await;
        let mut refused = 0;
        let end = tokio::time::Instant::now() + Duration::from_secs(2);
        while let Ok(Some(Ok(Message::Text(t)))) = tokio::time::timeout_at(end, ws.next()).await {
            if t.contains("exceeds") {
                refused += 1;
                break;
            }
        }
        told.add(format!("center seq 2^63 refused: {refused}"));
        let frame = format!(r#"{{"robot":"evil","seq":1,"type":"fly","pad":"{}"}}"#, "x".repeat(2000));
        let t0 = Instant::now();
        let mut cut = false;
        while t0.elapsed() < Duration::from_secs(10) {
            match tokio::time::timeout(Duration::from_secs(1), ws.send(Message::Text(frame.clone().into()))).await {
                Ok(Ok(())) => {}
                _ => {
                    cut = true;
                    break;
                }
            }
        }
        told.add(format!("center robot that never reads cut off: {cut}"));
    }
    held.retain(|s| s.peer_addr().is_ok());
    let more = 200usize.saturating_sub(held.len());
    if let Ok(h) = storey_net::probe::half_open(addr, more, b"GET /api/parcels HTTP/1.1\r\nhost: x\r\n").await {
        held.extend(h);
    }
}

fn main() {
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let soak_s = std::env::var("STOREY_SOAK_S").ok().and_then(|v| v.parse::<u64>().ok()).unwrap_or(120);
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let dir = tempfile::tempdir().unwrap();

    // The elevator server: building B without people, 20× real time; calls that wait for
    // room wait for up to an hour of bank time (the good clients queue behind each other).
    let mut spec = BuildingSpec::builtin("B").unwrap();
    spec.people.per_floor = 0;
    let site = SiteOptions { queue_timeout_s: 3600.0, ..SiteOptions::default() };
    let options = ServerOptions {
        site,
        speed: 20.0,
        tick_s: 0.05,
        client_id: "soak".into(),
        client_secret: "s3".into(),
        ..ServerOptions::default()
    };
    let bank = rt.block_on(Server::start(Sim::new(spec), options, "127.0.0.1:0".parse().unwrap())).unwrap();

    // The center: 50 robots with 4 parcels each, and the hostile robot's own account.
    let db = dir.path().join("soak.sqlite");
    let copts = CenterOptions { box_capacity: PARCELS_PER_ROBOT, absent_timeout_s: 60.0, ..CenterOptions::default() };
    let mut c = Center::new(Box::new(SqliteStore::open(&db).unwrap()), copts, Box::new(AsGiven)).unwrap();
    for r in 0..ROBOTS {
        let rec = c.add_recipient(&format!("R{r}"), &format!("{}", 100 + r), "x", 0.0).unwrap();
        for k in 0..PARCELS_PER_ROBOT {
            c.add_parcel(&format!("P{r}-{k}"), rec, 0.0).unwrap();
        }
        c.add_robot(&format!("r{r}"), &format!("token-{r}"), 0.0).unwrap();
    }
    c.add_robot("evil", "evil-token", 0.0).unwrap();
    let (tx, answers) = std::sync::mpsc::channel::<String>();
    std::thread::spawn(move || {
        let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
        for link in answers {
            let _ = agent.post(&format!("{link}/here")).send("");
        }
    });
    let notifier = Arc::new(Recipients(Mutex::new(tx)));
    let hash = storey_center::center::hash_token(OPERATOR);
    let center =
        rt.block_on(CenterServer::start(c, &hash, notifier, Vec::new(), "127.0.0.1:0".parse().unwrap())).unwrap();
    let (eurl, curl) = (bank.url(), center.url());
    let caddr: std::net::SocketAddr = curl.trim_start_matches("http://").parse().unwrap();

    let peak = Arc::new(Mutex::new(0.0f64));
    let warm = Arc::new(Mutex::new(f64::NAN));
    let done = Arc::new(AtomicBool::new(false));
    let t0 = Instant::now();
    // Resident memory once every good client is connected (10 s in), then its highest.
    let sampler = {
        let (peak, warm, done) = (peak.clone(), warm.clone(), done.clone());
        std::thread::spawn(move || {
            while !done.load(Ordering::SeqCst) {
                let r = resident_mb();
                if t0.elapsed() >= Duration::from_secs(10) {
                    let mut w = warm.lock().unwrap();
                    if w.is_nan() {
                        *w = r;
                    }
                    drop(w);
                    let mut p = peak.lock().unwrap();
                    *p = p.max(r);
                }
                std::thread::sleep(Duration::from_millis(250));
            }
        })
    };
    let deadline = t0 + Duration::from_secs(soak_s + 60);

    // Good clients: the elevator's robots on threads, the center's as processes.
    let riders: Vec<_> = (0..ROBOTS)
        .map(|i| {
            let u = eurl.clone();
            std::thread::spawn(move || elevator_robot(u, i))
        })
        .collect();
    let exe = env!("CARGO_BIN_EXE_storey");
    let mut children: Vec<std::process::Child> = (0..ROBOTS)
        .filter_map(|r| {
            std::process::Command::new(exe)
                .args(["center", "demo-robot", "--url", &curl, "--robot", &format!("r{r}")])
                .args(["--token", &format!("token-{r}"), "--drive", "0.5"])
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::null())
                .spawn()
                .ok()
        })
        .collect();
    // The operator polls while all this goes on.
    let operator_lat = Arc::new(Mutex::new(Vec::new()));
    let operator_fail = Arc::new(AtomicUsize::new(0));
    let poller = {
        let (lat, fail, done, u) = (operator_lat.clone(), operator_fail.clone(), done.clone(), curl.clone());
        std::thread::spawn(move || {
            let agent: ureq::Agent = ureq::Agent::config_builder()
                .http_status_as_error(false)
                .timeout_global(Some(Duration::from_secs(5)))
                .build()
                .into();
            while !done.load(Ordering::SeqCst) {
                let t = Instant::now();
                match agent
                    .get(&format!("{u}/api/parcels"))
                    .header("Authorization", &format!("Bearer {OPERATOR}"))
                    .call()
                {
                    Ok(r) if r.status() == 200 => lat.lock().unwrap().push(t.elapsed().as_secs_f64() * 1e3),
                    _ => {
                        fail.fetch_add(1, Ordering::SeqCst);
                    }
                }
                std::thread::sleep(Duration::from_millis(100));
            }
        })
    };

    // The hostile client, round after round until the soak time is up.
    let told = Told::default();
    let mut rounds = 0;
    rt.block_on(async {
        let (mut held_e, mut held_c) = (Vec::new(), Vec::new());
        while t0.elapsed() < Duration::from_secs(soak_s) {
            attack_elevator(&eurl, bank.addr(), &told, &mut held_e).await;
            attack_center(&curl, caddr, &told, &mut held_c).await;
            rounds += 1;
        }
    });

    // The good clients finish (or the deadline passes).
    let mut served = 0;
    let mut pings = Vec::new();
    for r in riders {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break;
        }
        if let Ok((s, p)) = r.join() {
            served += s;
            pings.extend(p);
        }
    }
    for ch in &mut children {
        while Instant::now() < deadline && matches!(ch.try_wait(), Ok(None)) {
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = ch.kill();
        let _ = ch.wait();
    }
    done.store(true, Ordering::SeqCst);
    let _ = sampler.join();
    let _ = poller.join();
    let rss1 = resident_mb();
    rt.block_on(async {
        center.shutdown().await;
        bank.shutdown().await;
    });
    let store = SqliteStore::open(&db).unwrap();
    let parcels = store.parcels().unwrap();
    let handled = parcels.iter().filter(|p| matches!(p.state.as_str(), "delivered" | "returned")).count();
    let mut op = operator_lat.lock().unwrap().clone();
    println!("soak: {soak_s} s of attack, {rounds} rounds, {:.0} s in all", t0.elapsed().as_secs_f64());
    println!(
        "soak: elevator: {served} of {} rides served; ping p50 {:.1} ms, p99 {:.1} ms ({} pings)",
        ROBOTS * 2,
        quantile(&mut pings, 0.5),
        quantile(&mut pings, 0.99),
        pings.len()
    );
    println!(
        "soak: center: {handled} of {} parcels delivered or returned; operator p50 {:.1} ms, p99 {:.1} ms ({} polls, {} failed)",
        parcels.len(),
        quantile(&mut op, 0.5),
        quantile(&mut op, 0.99),
        op.len(),
        operator_fail.load(Ordering::SeqCst)
    );
    let (peak, warm) = (*peak.lock().unwrap(), *warm.lock().unwrap());
    println!(
        "soak: resident memory {warm:.0} MB 10 s in (every client connected), {peak:.0} MB at most after, {rss1:.0} MB at the end (+{:.0} MB)",
        peak - warm
    );
    for (what, n) in told.0.lock().unwrap().iter() {
        println!("soak: hostile: {what} x{n}");
    }
}
