//! Load on the simulated bank over loopback: 200 clients × 50 destination calls each, every
//! client on its own socket sending its next call when the last was acknowledged. Prints
//! lost and duplicated replies (both must be 0), reply latency p50/p99 and calls per
//! second. Bounded: it stops after 120 s whatever happened. A benchmark, not a test.
//!
//! `cargo bench -p storey-elevator --bench load` (set `STOREY_LOAD_CLIENTS` /
//! `STOREY_LOAD_CALLS` for other sizes).

use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use storey_elevator::SiteOptions;
use storey_elevator::client::basic_auth;
use storey_elevator::server::{Server, ServerOptions};
use storey_sim::{BuildingSpec, Sim};
use tokio_tungstenite::tungstenite::{Message, client::IntoClientRequest};

fn env(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// One client's run: (latencies in ms, replies per request id).
async fn client(url: String, token: String, id: usize, calls: usize) -> (Vec<f64>, BTreeMap<u64, (u32, u32)>) {
    let ws_url = format!("ws{}/stream-v2?accessToken={token}", url.strip_prefix("http").unwrap());
    let mut req = ws_url.into_client_request().unwrap();
    req.headers_mut().insert("Sec-WebSocket-Protocol", "koneapi".parse().unwrap());
    let (mut ws, _) = tokio_tungstenite::connect_async(req).await.expect("socket");
    let mut lat = Vec::with_capacity(calls);
    let mut seen: BTreeMap<u64, (u32, u32)> = BTreeMap::new();
    for n in 0..calls {
        let rid = (id * 1_000_000 + n) as u64;
        let (from, to) = (1000 + 1000 * ((id + n) % 8) as u64, 1000 + 1000 * ((id + n + 3) % 8) as u64);
        let f = json!({"type":"lift-call-api-v2","buildingId":"building:storey","groupId":"1","callType":"action",
            "payload":{"request_id":rid,"area":from,"time":"2026-12-17T00:00:00Z","terminal":1,
            "call":{"action":2,"destination":to}}});
        let t0 = Instant::now();
        ws.send(Message::Text(f.to_string().into())).await.expect("send");
        seen.entry(rid).or_default();
        // Until this call's ack and result are in (counting every reply that arrives).
        loop {
            let Ok(Some(Ok(Message::Text(t)))) = tokio::time::timeout(Duration::from_secs(10), ws.next()).await else {
                return (lat, seen);
            };
            let v: Value = serde_json::from_str(&t).unwrap_or(Value::Null);
            let Some(r) = v["requestId"].as_u64() else { continue };
            let e = seen.entry(r).or_default();
            if v["type"] == "ok" {
                e.0 += 1;
                if r == rid {
                    lat.push(t0.elapsed().as_secs_f64() * 1e3);
                }
            } else if v["callType"] == "action" {
                e.1 += 1;
            }
            if seen.get(&rid).is_some_and(|&(a, b)| a >= 1 && b >= 1) {
                break;
            }
        }
    }
    let _ = ws.close(None).await;
    (lat, seen)
}

fn main() {
    // `cargo bench` passes `--bench`; a `cargo test` run of benches only checks it builds.
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let (clients, calls) = (env("STOREY_LOAD_CLIENTS", 200), env("STOREY_LOAD_CALLS", 50));
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let mut spec = BuildingSpec::builtin("B").unwrap();
    spec.people.per_floor = 0;
    // The limiter is not what is measured: each client may send as fast as replies come.
    let site = SiteOptions { max_frames_per_s: 100_000, ..SiteOptions::default() };
    let options = ServerOptions {
        site,
        speed: 1.0,
        tick_s: 0.05,
        client_id: "load".into(),
        client_secret: "s3".into(),
        ..ServerOptions::default()
    };
    rt.block_on(async move {
        let server = Server::start(Sim::new(spec), options, "127.0.0.1:0".parse().unwrap()).await.unwrap();
        let url = server.url();
        let u = url.clone();
        let token = tokio::task::spawn_blocking(move || {
            let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
            let mut r = agent
                .post(&format!("{u}/api/v2/oauth2/token"))
                .header("Authorization", &basic_auth("load", "s3"))
                .header("Content-Type", "application/x-www-form-urlencoded")
                .send("grant_type=client_credentials&scope=callgiving%2Fgroup%3Astorey%3A1")
                .unwrap();
            let v: Value = serde_json::from_str(&r.body_mut().read_to_string().unwrap()).unwrap();
            v["access_token"].as_str().unwrap().to_string()
        })
        .await
        .unwrap();
        let t0 = Instant::now();
        let tasks: Vec<_> = (0..clients).map(|i| tokio::spawn(client(url.clone(), token.clone(), i, calls))).collect();
        let all = tokio::time::timeout(Duration::from_secs(120), futures_util::future::join_all(tasks)).await;
        let wall = t0.elapsed().as_secs_f64();
        let Ok(results) = all else {
            println!("load: not finished within 120 s");
            return;
        };
        let (mut lat, mut lost, mut dup, mut replied) = (Vec::new(), 0usize, 0usize, 0usize);
        for r in results {
            let (l, seen) = r.expect("client task");
            lat.extend(l);
            for &(acks, res) in seen.values() {
                match (acks, res) {
                    (1, 1) => replied += 1,
                    (0, _) | (_, 0) => lost += 1,
                    _ => dup += 1,
                }
            }
            lost += calls.saturating_sub(seen.len());
        }
        lat.sort_by(f64::total_cmp);
        let q = |p: f64| lat.get(((lat.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(f64::NAN);
        println!(
            "load: {clients} clients x {calls} calls: {replied} replied, {lost} lost, {dup} duplicated; reply p50 {:.2} ms, p99 {:.2} ms; {:.0} calls/s over {wall:.2} s",
            q(0.5),
            q(0.99),
            replied as f64 / wall,
        );
        server.shutdown().await;
    });
}
