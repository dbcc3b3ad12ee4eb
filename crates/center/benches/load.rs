//! Load on the control center over loopback: 50 scripted robots and 5,000 parcels (100 per
//! robot, one tour each), every parcel arriving, its recipient answering through the link
//! the notifier carried, and the robot delivering; a position heartbeat before each stop.
//! Prints the p50/p99 latency of robot reports (message sent → its acknowledgement), the
//! database size, and the lost or duplicated state transitions (both must be 0). Bounded:
//! it stops after 300 s whatever happened. A benchmark, not a test.
//!
//! `cargo bench -p storey-center --bench load` (`STOREY_LOAD_ROBOTS`, `STOREY_LOAD_PARCELS`
//! for other sizes).

use futures_util::{SinkExt, StreamExt};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use storey_center::center::{AsGiven, Center, CenterOptions};
use storey_center::link::{CenterMsg, RobotLink, RobotMsg};
use storey_center::server::{CenterServer, Notifier};
use storey_center::store::{SqliteStore, Store};
use tokio_tungstenite::tungstenite::Message;

/// Hands every notice's link to the "recipients" (a channel the bench answers from).
struct Recipients(Mutex<std::sync::mpsc::Sender<String>>);

impl Notifier for Recipients {
    fn notify(&self, body: &str) -> Result<(), String> {
        let v: serde_json::Value = serde_json::from_str(body).map_err(|e| e.to_string())?;
        let link = v["link"].as_str().ok_or("no link")?.to_string();
        self.0.lock().map_err(|_| "poisoned")?.send(link).map_err(|e| e.to_string())
    }
}

fn env(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// One robot's tour; returns the report latencies (ms).
async fn robot(url: String, id: String, token: String) -> Vec<f64> {
    let ws_url = format!("ws{}/robot", url.strip_prefix("http").unwrap());
    let (mut ws, _) = tokio_tungstenite::connect_async(&ws_url).await.expect("robot socket");
    let mut link = RobotLink::new(&id, &token);
    for f in link.connect() {
        ws.send(Message::Text(f.into())).await.unwrap();
    }
    let mut sent: std::collections::HashMap<u64, Instant> = Default::default();
    let mut lat = Vec::new();
    let send = |link: &mut RobotLink, m: RobotMsg, sent: &mut std::collections::HashMap<u64, Instant>| {
        let f = link.send(m);
        let seq = serde_json::from_str::<serde_json::Value>(&f).unwrap()["seq"].as_u64().unwrap();
        sent.insert(seq, Instant::now());
        f
    };
    let f = send(&mut link, RobotMsg::Departure, &mut sent);
    ws.send(Message::Text(f.into())).await.unwrap();
    let mut stops = std::collections::VecDeque::new();
    let mut at_door: Option<String> = None;
    let mut toured = false;
    loop {
        let Ok(Some(Ok(Message::Text(t)))) = tokio::time::timeout(Duration::from_secs(60), ws.next()).await else {
            break;
        };
        match link.receive(&t) {
            Some(CenterMsg::Ack { seq, .. }) => {
                if let Some(t0) = sent.remove(&seq) {
                    lat.push(t0.elapsed().as_secs_f64() * 1e3);
                }
            }
            Some(CenterMsg::Tour { stops: s, .. }) if !toured => {
                toured = true;
                stops = s.into();
            }
            Some(CenterMsg::OpenBox { parcel }) if at_door.as_deref() == Some(&parcel) => {
                at_door = None;
                let f = send(&mut link, RobotMsg::Delivered { parcel }, &mut sent);
                ws.send(Message::Text(f.into())).await.unwrap();
            }
            _ => {}
        }
        if toured && at_door.is_none() {
            match stops.pop_front() {
                Some(s) => {
                    let p = RobotMsg::Position {
                        floor: "1".into(),
                        x: 1.0,
                        y: 2.0,
                        yaw: 0.0,
                        battery: Some(0.8),
                        state: "driving".into(),
                    };
                    let f = send(&mut link, p, &mut sent);
                    ws.send(Message::Text(f.into())).await.unwrap();
                    at_door = Some(s.parcel.clone());
                    let f = send(&mut link, RobotMsg::Arrived { parcel: s.parcel }, &mut sent);
                    ws.send(Message::Text(f.into())).await.unwrap();
                }
                None if link.pending() == 0 => break,
                None => {}
            }
        }
    }
    let _ = ws.close(None).await;
    lat
}

fn main() {
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let (robots, parcels) = (env("STOREY_LOAD_ROBOTS", 50), env("STOREY_LOAD_PARCELS", 5000));
    let per = parcels.div_ceil(robots);
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("load.sqlite");
    let options = CenterOptions { box_capacity: per, absent_timeout_s: 600.0, ..CenterOptions::default() };
    let mut c = Center::new(Box::new(SqliteStore::open(&db).unwrap()), options, Box::new(AsGiven)).unwrap();
    let t0 = Instant::now();
    for r in 0..robots {
        let rec = c.add_recipient(&format!("R{r}"), &format!("{}", 100 + r), "x", 0.0).unwrap();
        for k in 0..per {
            c.add_parcel(&format!("P{r}-{k}"), rec, 0.0).unwrap();
        }
        c.add_robot(&format!("r{r}"), &format!("token-{r}"), 0.0).unwrap();
    }
    println!("load: {parcels} parcels and {robots} robots created in {:.1} s", t0.elapsed().as_secs_f64());
    let (tx, answers) = std::sync::mpsc::channel::<String>();
    // Recipients answer each link as it arrives.
    std::thread::spawn(move || {
        let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
        for link in answers {
            let _ = agent.post(&format!("{link}/here")).send("");
        }
    });
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async move {
        let notifier = Arc::new(Recipients(Mutex::new(tx)));
        let server = CenterServer::start(c, &storey_center::center::hash_token("operator-token-load"), notifier, Vec::new(), "127.0.0.1:0".parse().unwrap()).await.unwrap();
        let url = server.url();
        let t0 = Instant::now();
        // Robots depart one after another so each takes its own parcels (box = per).
        let mut tasks = Vec::new();
        for r in 0..robots {
            tasks.push(tokio::spawn(robot(url.clone(), format!("r{r}"), format!("token-{r}"))));
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let all = tokio::time::timeout(Duration::from_secs(300), futures_util::future::join_all(tasks)).await;
        let wall = t0.elapsed().as_secs_f64();
        server.shutdown().await;
        let Ok(results) = all else {
            println!("load: not finished within 300 s");
            return;
        };
        let mut lat: Vec<f64> = results.into_iter().flat_map(|r| r.unwrap_or_default()).collect();
        lat.sort_by(f64::total_cmp);
        let q = |p: f64| lat.get(((lat.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(f64::NAN);
        // Every parcel's audited life, from the database file.
        let s = SqliteStore::open(&db).unwrap();
        let audit = s.audit(0).unwrap();
        let mut lives: std::collections::HashMap<String, Vec<String>> = Default::default();
        for a in audit.iter().filter(|a| a.entity == "parcel") {
            lives.entry(a.entity_id.clone()).or_default().push(a.to.clone());
        }
        let want = ["received", "loaded", "en_route", "arrived", "delivered"];
        let lost = s.parcels().unwrap().iter().filter(|p| p.state.as_str() != "delivered").count();
        let dup = lives.values().filter(|l| l.len() > want.len()).count();
        let wrong = lives.values().filter(|l| l.iter().map(String::as_str).ne(want)).count();
        let size = |p: &std::path::Path| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
        let bytes = size(&db) + size(&db.with_extension("sqlite-wal"));
        println!(
            "load: {robots} robots, {parcels} parcels in {wall:.1} s: {} reports, p50 {:.2} ms, p99 {:.2} ms; {lost} not delivered, {dup} duplicated, {wrong} off the legal path; database {:.1} MB ({} audit lines)",
            lat.len(),
            q(0.5),
            q(0.99),
            bytes as f64 / 1e6,
            audit.len()
        );
    });
}
