//! The center's server against hostile and careless clients, on loopback sockets with a
//! real SQLite file: a robot that never reads its frames is cut off instead of growing the
//! server's memory; a sequence number past what the database keeps is refused loudly, not
//! taken for a duplicate; sockets that never finish their headers are cut off while the
//! operator is served; every response carries the security headers; the OpenAPI document
//! gives every response its required description.

use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use std::sync::Arc;
use std::time::{Duration, Instant};
use storey_center::center::{AsGiven, Center, CenterOptions};
use storey_center::server::{CenterServer, Webhook};
use storey_center::store::SqliteStore;
use tokio_tungstenite::tungstenite::Message;

const OPERATOR: &str = "operator-token-hostile";

fn start(rt: &tokio::runtime::Runtime, dir: &std::path::Path, options: CenterOptions) -> CenterServer {
    let store = SqliteStore::open(&dir.join("center.sqlite")).unwrap();
    let mut c = Center::new(Box::new(store), options, Box::new(AsGiven)).unwrap();
    c.add_robot("r1", "t1", 0.0).unwrap();
    c.add_robot("r2", "t2", 0.0).unwrap();
    // Notices go nowhere (no gateway listens on port 9 of loopback).
    let notifier = Arc::new(Webhook { url: "http://127.0.0.1:9/".into() });
    let hash = storey_center::center::hash_token(OPERATOR);
    rt.block_on(CenterServer::start(c, &hash, notifier, Vec::new(), "127.0.0.1:0".parse().unwrap())).unwrap()
}

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn robot(url: &str, id: &str, token: &str) -> Ws {
    let ws_url = format!("ws{}/robot", url.strip_prefix("http").unwrap());
    let (mut ws, _) = tokio_tungstenite::connect_async(ws_url).await.unwrap();
    let hello = format!(r#"{{"robot":"{id}","seq":0,"type":"hello","token":"{token}"}}"#);
    ws.send(Message::Text(hello.into())).await.unwrap();
    let welcome = next(&mut ws).await.expect("a welcome");
    assert!(welcome.contains("welcome"), "{welcome}");
    ws
}

async fn next(ws: &mut Ws) -> Option<String> {
    loop {
        match tokio::time::timeout(Duration::from_secs(3), ws.next()).await {
            Ok(Some(Ok(Message::Text(t)))) => return Some(t.to_string()),
            Ok(Some(Ok(_))) => continue,
            _ => return None,
        }
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap()
}

/// A robot that sends and never reads: its refusals fill its queue
/// (`ROBOT_QUEUE_FRAMES`), then it is disconnected; before, the queue had no bound (1000
/// refused 60 kB frames grew the server by 86 MB). Another robot is served throughout.
#[test]
fn a_robot_that_never_reads_is_cut_off_and_the_others_are_served() {
    let rt = runtime();
    let dir = tempfile::tempdir().unwrap();
    let server = start(&rt, dir.path(), CenterOptions::default());
    let url = server.url();
    rt.block_on(async {
        let mut good = robot(&url, "r2", "t2").await;
        let bad = robot(&url, "r1", "t1").await;
        let (mut tx, _rx_never_read) = bad.split();
        // Small bad frames: each is refused with a short message (never an echo of it).
        let frame = format!(r#"{{"robot":"r1","seq":1,"type":"fly","pad":"{}"}}"#, "x".repeat(2000));
        let started = Instant::now();
        let mut sent = 0usize;
        let mut cut = false;
        while started.elapsed() < Duration::from_secs(30) {
            let r = tokio::time::timeout(Duration::from_secs(2), tx.send(Message::Text(frame.clone().into()))).await;
            match r {
                Ok(Ok(())) => sent += 1,
                Ok(Err(_)) | Err(_) => {
                    cut = true;
                    break;
                }
            }
            if sent.is_multiple_of(2000) {
                tokio::task::yield_now().await;
            }
        }
        assert!(cut, "{sent} frames sent in 30 s and the robot that never reads is still connected");
        let g = r#"{"robot":"r2","seq":1,"type":"departure"}"#;
        good.send(Message::Text(g.into())).await.unwrap();
        let reply = next(&mut good).await.unwrap_or_default();
        assert!(reply.contains("\"seq\":1"), "{reply}");
    });
    rt.block_on(server.shutdown());
}

/// Sequence numbers are u64 on the wire and compared as u64; one past 2^63 − 1 (what the
/// database keeps) is refused with 400 and a reason. Before, 2^63 was cast to a negative
/// number and acknowledged as a duplicate: the message silently lost.
#[test]
fn a_sequence_number_past_what_the_center_keeps_is_refused_loudly() {
    let rt = runtime();
    let dir = tempfile::tempdir().unwrap();
    let server = start(&rt, dir.path(), CenterOptions::default());
    let url = server.url();
    rt.block_on(async {
        let mut ws = robot(&url, "r1", "t1").await;
        let at = |seq: u64| format!(r#"{{"robot":"r1","seq":{seq},"type":"departure"}}"#);
        ws.send(Message::Text(at(1u64 << 63).into())).await.unwrap();
        let v: Value = serde_json::from_str(&next(&mut ws).await.unwrap()).unwrap();
        assert_eq!(v["type"], "refused", "{v}");
        assert_eq!(v["status"], 400, "{v}");
        assert!(v["message"].as_str().unwrap().contains("exceeds"), "{v}");
        // The largest kept number is applied, and is then the robot's last.
        ws.send(Message::Text(at(i64::MAX as u64).into())).await.unwrap();
        let v: Value = serde_json::from_str(&next(&mut ws).await.unwrap()).unwrap();
        assert_eq!((v["type"].as_str(), v["duplicate"].as_bool()), (Some("ack"), Some(false)), "{v}");
    });
    rt.block_on(server.shutdown());
}

/// 200 sockets that send part of a request head and stop: cut off after the header
/// timeout; the operator's API answers meanwhile.
#[test]
fn half_open_requests_are_cut_off_and_the_operator_is_served() {
    let rt = runtime();
    let dir = tempfile::tempdir().unwrap();
    let server = start(&rt, dir.path(), CenterOptions { header_timeout_s: 0.5, ..CenterOptions::default() });
    let url = server.url();
    let addr: std::net::SocketAddr = url.trim_start_matches("http://").parse().unwrap();
    rt.block_on(async {
        let started = Instant::now();
        let mut slow =
            storey_net::probe::half_open(addr, 200, b"GET /api/parcels HTTP/1.1\r\nhost: x\r\n").await.unwrap();
        let u = url.clone();
        let status = tokio::task::spawn_blocking(move || {
            let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
            let r =
                agent.get(&format!("{u}/api/parcels")).header("Authorization", &format!("Bearer {OPERATOR}")).call();
            r.unwrap().status().as_u16()
        })
        .await
        .unwrap();
        assert_eq!(status, 200);
        let open = storey_net::probe::first_still_open(&mut slow, Duration::from_secs(5)).await;
        assert_eq!(open, None, "a half-open socket still held");
        assert!(started.elapsed() < Duration::from_secs(4), "{:?}", started.elapsed());
    });
    rt.block_on(server.shutdown());
}

#[test]
fn responses_carry_security_headers_and_the_openapi_document_describes_every_response() {
    let rt = runtime();
    let dir = tempfile::tempdir().unwrap();
    let server = start(&rt, dir.path(), CenterOptions::default());
    let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
    for path in ["/dashboard", "/r/0123456789abcdef0123456789abcdef", "/api/parcels", "/openapi.json"] {
        let r = agent.get(&format!("{}{path}", server.url())).call().unwrap();
        let h = |name: &str| r.headers().get(name).and_then(|v| v.to_str().ok()).unwrap_or("").to_string();
        assert_eq!(h("x-content-type-options"), "nosniff", "{path}");
        assert_eq!(h("referrer-policy"), "no-referrer", "{path}");
        assert_eq!(h("cache-control"), "no-store", "{path}");
        assert_eq!(h("x-frame-options"), "DENY", "{path}");
    }
    let mut r = agent.get(&format!("{}/openapi.json", server.url())).call().unwrap();
    let doc: Value = serde_json::from_str(&r.body_mut().read_to_string().unwrap()).unwrap();
    let mut responses = 0;
    for (path, ops) in doc["paths"].as_object().unwrap() {
        for (method, op) in ops.as_object().unwrap() {
            for (code, resp) in op["responses"].as_object().unwrap() {
                let d = resp["description"].as_str().unwrap_or("");
                assert!(!d.is_empty(), "{method} {path} response {code} has no description");
                responses += 1;
            }
        }
    }
    assert!(responses >= 20, "{responses}");
    rt.block_on(server.shutdown());
}

/// `/openapi.json` passes an independent validator, `openapi-spec-validator` (PyPI, in the
/// venv `.ci/run` makes: `STOREY_OPENAPI_PYTHON`); it once failed it (a response without
/// its required `description`), so generated clients could refuse it. Without the venv the
/// test says so and passes, unless `STOREY_REQUIRE_OPENAPI=1` (CI).
#[test]
fn the_openapi_document_passes_an_independent_validator() {
    let Some(python) = std::env::var("STOREY_OPENAPI_PYTHON").ok() else {
        assert!(
            std::env::var("STOREY_REQUIRE_OPENAPI").is_err(),
            "STOREY_REQUIRE_OPENAPI=1 but no STOREY_OPENAPI_PYTHON"
        );
        eprintln!("skipped: STOREY_OPENAPI_PYTHON (a python with openapi-spec-validator) is not set");
        return;
    };
    let rt = runtime();
    let dir = tempfile::tempdir().unwrap();
    let server = start(&rt, dir.path(), CenterOptions::default());
    let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
    let mut r = agent.get(&format!("{}/openapi.json", server.url())).call().unwrap();
    let doc = r.body_mut().read_to_string().unwrap();
    rt.block_on(server.shutdown());
    let path = dir.path().join("openapi.json");
    std::fs::write(&path, &doc).unwrap();
    let o = std::process::Command::new(python)
        .args(["-m", "openapi_spec_validator"])
        .arg(&path)
        .output()
        .expect("the validator runs");
    let said = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success() && said.contains("OK"), "{said}");
}
