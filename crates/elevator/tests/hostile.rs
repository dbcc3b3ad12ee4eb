//! The server against hostile and careless clients, on loopback sockets: a call cancelled
//! only by its own session with a token for its group; a live session taken over only by
//! its own token; ids nobody can guess; token scopes of this site only; limits per token
//! and per session with a clear refusal; a flood of other sessions' calls that fills the
//! cars without cancelling a good client's call; a client that subscribes again on every
//! event (as KONE's example client does) served; sockets that never finish their headers
//! cut off while a good client is served.

use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::time::{Duration, Instant};
use storey_elevator::SiteOptions;
use storey_elevator::server::{Server, ServerOptions};
use storey_sim::Sim;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;

mod common;
use common::*;

const GROUP: &str = "callgiving/group:storey:1";

/// Sends `frame` and returns the frames that answer it (by request id), within 3 s.
async fn ask(ws: &mut Ws, frame: Value) -> Vec<Value> {
    let rid = frame.get("requestId").or_else(|| frame["payload"].get("request_id")).cloned().unwrap();
    ws.send(Message::Text(frame.to_string().into())).await.unwrap();
    let mut got = Vec::new();
    let end = tokio::time::Instant::now() + Duration::from_secs(3);
    while let Ok(Some(Ok(m))) = tokio::time::timeout_at(end, ws.next()).await {
        let Message::Text(t) = m else { continue };
        let v: Value = serde_json::from_str(&t).unwrap();
        if v["requestId"] == rid {
            got.push(v.clone());
            // A reply, and a result after a 201 to a call or a common request.
            let done = v["statusCode"].as_u64().is_some_and(|s| s != 201) || v.get("callType").is_some();
            if done || frame["type"] == "create-session" || frame["type"] == "resume-session" {
                break;
            }
            if frame["type"] == "site-monitoring" || frame["callType"] == "delete" {
                break;
            }
        }
    }
    got
}

fn status(frames: &[Value]) -> u64 {
    frames.first().and_then(|f| f["statusCode"].as_u64()).unwrap_or(0)
}

fn call(rid: u64, from: u64, to: u64) -> Value {
    json!({"type":"lift-call-api-v2","buildingId":"building:storey","groupId":"1","callType":"action",
        "payload":{"request_id":rid,"area":from,"time":"2026-12-17T00:00:00Z","terminal":1,
        "call":{"action":2,"destination":to}}})
}

fn delete(rid: &str, sid: u64) -> Value {
    json!({"type":"lift-call-api-v2","requestId":rid,"buildingId":"building:storey","groupId":"1",
        "callType":"delete","payload":{"session_id":sid}})
}

fn monitor(rid: &str, topics: &[String]) -> Value {
    json!({"type":"site-monitoring","requestId":rid,"buildingId":"building:storey","groupId":"1",
        "callType":"monitor","payload":{"sub":"t","duration":300,"subtopics":topics}})
}

fn ping(rid: &str) -> Value {
    json!({"type":"common-api","requestId":rid,"buildingId":"building:storey","groupId":"1","callType":"ping"})
}

/// The call's id from the frames answering it.
fn call_id(frames: &[Value]) -> u64 {
    frames.iter().find_map(|f| f["data"]["session_id"].as_u64()).unwrap_or_else(|| panic!("no call id: {frames:?}"))
}

async fn session(ws: &mut Ws) -> String {
    let r = ask(ws, json!({"type":"create-session","requestId":"s"})).await;
    r[0]["data"]["sessionId"].as_str().unwrap().to_string()
}

#[test]
fn a_call_is_cancelled_only_by_its_own_session_with_a_token_for_its_group() {
    let rt = runtime();
    let server = serve(&rt, SiteOptions::default());
    let url = server.url();
    rt.block_on(async {
        let mut owner = raw(&url, GROUP).await.unwrap();
        session(&mut owner).await;
        let sid = call_id(&ask(&mut owner, call(1, 3000, 7000)).await);
        // Another client with a token for the group: as if the call did not exist.
        let mut other = raw(&url, GROUP).await.unwrap();
        session(&mut other).await;
        let r = ask(&mut other, delete("d1", sid)).await;
        assert_eq!(status(&r), 404, "{r:?}");
        // A token without the group's scope: refused before anything is looked up.
        let mut weak = raw(&url, "application/inventory").await.unwrap();
        let r = ask(&mut weak, delete("d2", sid)).await;
        assert_eq!(status(&r), 403, "{r:?}");
        // The call is still there: its owner cancels it.
        let r = ask(&mut owner, delete("d3", sid)).await;
        assert_eq!(status(&r), 202, "{r:?}");
        assert_eq!(server.with(|s| s.active_calls()), 0);
    });
    rt.block_on(server.shutdown());
}

#[test]
fn a_live_session_is_taken_over_only_by_its_own_token() {
    let rt = runtime();
    let server = serve(&rt, SiteOptions::default());
    let url = server.url();
    rt.block_on(async {
        let tok = token(&url, GROUP).await;
        let mut victim = raw_with(&url, &tok).await.unwrap();
        let sid = session(&mut victim).await;
        // Another token, even one for the same group, cannot take the live session.
        let mut thief = raw(&url, GROUP).await.unwrap();
        let resume = json!({"type":"resume-session","requestId":"r","sessionId":sid,"resendLatestStateUpToSeconds":60});
        let r = ask(&mut thief, resume.clone()).await;
        assert_eq!(status(&r), 409, "{r:?}");
        // The victim was not disturbed.
        assert_eq!(status(&ask(&mut victim, ping("p")).await), 201);
        // Its own token on a new socket (a client that lost its connection) may.
        let mut again = raw_with(&url, &tok).await.unwrap();
        assert_eq!(status(&ask(&mut again, resume).await), 201);
        let closed = tokio::time::timeout(Duration::from_secs(3), async {
            while let Some(Ok(m)) = victim.next().await {
                if let Message::Close(Some(f)) = m {
                    return Some(u16::from(f.code));
                }
            }
            None
        })
        .await;
        assert_eq!(closed.ok().flatten(), Some(4000));
    });
    rt.block_on(server.shutdown());
}

#[test]
fn call_and_session_ids_cannot_be_guessed() {
    let rt = runtime();
    let server = serve(&rt, SiteOptions::default());
    let url = server.url();
    rt.block_on(async {
        let mut ws = raw(&url, GROUP).await.unwrap();
        let sid = session(&mut ws).await;
        let hex = sid.strip_prefix("session-").unwrap();
        assert!(hex.len() == 32 && hex.chars().all(|c| c.is_ascii_hexdigit()), "{sid}");
        let mut ids = Vec::new();
        for i in 0..8 {
            ids.push(call_id(&ask(&mut ws, call(10 + i, 2000, 6000)).await));
        }
        ids.sort_unstable();
        // Sequential ids differ by 1; 53 random bits by about 2^50.
        let closest = ids.windows(2).map(|w| w[1] - w[0]).min().unwrap();
        assert!(closest > 1 << 20, "call ids {ids:?}");
        assert!(ids.iter().all(|&i| i < 1 << 53), "not JSON-safe: {ids:?}");
    });
    rt.block_on(server.shutdown());
}

#[test]
fn a_token_is_granted_only_scopes_of_this_site_and_limits_refuse_with_429() {
    let rt = runtime();
    let site = SiteOptions { max_calls_per_session: 3, ..SiteOptions::default() };
    let options = ServerOptions { max_tokens: 40, max_sockets_per_token: 2, ..options(site) };
    let server = rt.block_on(Server::start(quiet_b(), options, "127.0.0.1:0".parse().unwrap())).unwrap();
    let url = server.url();
    let post = |scope: String| {
        let u = url.clone();
        std::thread::spawn(move || post_token(&u, "robot:s3cret", &scope)).join().unwrap()
    };
    // Not of this site: a group it does not have, markup, a huge string, too many.
    for bad in ["callgiving/group:storey:9", "callgiving/group:storey:01", "callgiving/group:storey:<b>1</b>"] {
        let (s, body) = post(bad.to_string());
        assert_eq!(s, 400, "{bad}: {body}");
        assert!(body.len() < 400, "the refusal echoes the request: {body}");
    }
    // 1.5 MB of scope: refused on its length (413) before it is read whole.
    let huge = format!("grant_type=client_credentials&scope=callgiving/group:storey:1{}", "x".repeat(1_500_000));
    let head = rt.block_on(async {
        let mut s = tokio::net::TcpStream::connect(server.addr()).await.unwrap();
        let auth = storey_elevator::client::basic_auth("robot", "s3cret");
        let req = format!(
            "POST /api/v2/oauth2/token HTTP/1.1\r\nhost: x\r\nauthorization: {auth}\r\ncontent-type: application/x-www-form-urlencoded\r\ncontent-length: {}\r\n\r\n",
            huge.len()
        );
        s.write_all(req.as_bytes()).await.unwrap();
        // The server may answer and close before the body is all sent.
        let _ = s.write_all(huge.as_bytes()).await;
        let mut reply = vec![0u8; 64];
        let n = tokio::time::timeout(Duration::from_secs(5), s.read(&mut reply)).await.unwrap().unwrap_or(0);
        String::from_utf8_lossy(&reply[..n]).to_string()
    });
    assert!(head.starts_with("HTTP/1.1 413"), "a 1.5 MB token request: {head:?}");
    let (s, body) = post(vec![GROUP; 17].join(" "));
    assert_eq!(s, 400, "{body}");
    // A valid scope beside an invalid one: only the valid one is granted.
    let (s, body) = post(format!("{GROUP} callgiving/group:storey:2"));
    assert_eq!(s, 200, "{body}");
    assert_eq!(serde_json::from_str::<Value>(&body).unwrap()["scope"], GROUP);
    rt.block_on(async {
        // Sockets per token.
        let tok = token(&url, GROUP).await;
        let mut a = raw_with(&url, &tok).await.unwrap();
        let _b = raw_with(&url, &tok).await.unwrap();
        assert_eq!(raw_with(&url, &tok).await.err(), Some(429));
        // Calls per session.
        for i in 0..3 {
            assert_eq!(status(&ask(&mut a, call(i + 1, 2000, 5000)).await), 201);
        }
        let r = ask(&mut a, call(9, 2000, 5000)).await;
        assert_eq!(status(&r), 429, "{r:?}");
        assert!(r[0]["message"].as_str().unwrap().contains("3 calls in progress"), "{r:?}");
        // Subscriptions per session.
        let many: Vec<String> = (0..65).map(|i| format!("call_state/{i}/+")).collect();
        assert_eq!(status(&ask(&mut a, monitor("m", &many)).await), 429);
    });
    // Tokens: 40 live at most. Minting more evicts the oldest idle ones, never one in use.
    rt.block_on(async {
        let mut held = Vec::new();
        for _ in 0..40 {
            let tok = token(&url, GROUP).await;
            held.push(raw_with(&url, &tok).await.unwrap());
        }
        let (s, body) = tokio::task::spawn_blocking({
            let u = url.clone();
            move || post_token(&u, "robot:s3cret", GROUP)
        })
        .await
        .unwrap();
        assert_eq!(s, 429, "every token holds a socket: {body}");
        // One socket goes: its token may be replaced, the other 39 still serve.
        drop(held.pop());
        tokio::time::sleep(Duration::from_millis(200)).await;
        for _ in 0..5 {
            let _fresh = token(&url, GROUP).await;
        }
        for ws in &mut held {
            assert_eq!(status(&ask(ws, ping("p")).await), 201);
        }
    });
    rt.block_on(server.shutdown());
}

/// 100 sessions (over 13 tokens) call from floors 1 and 8 at once, more than both cars
/// hold; a good client's call given while they board waits its turn and is served (before,
/// it was cancelled `no_lifts_available` as long as the flood's calls were aboard).
#[test]
fn a_flood_of_calls_filling_both_cars_does_not_cancel_a_good_call() {
    let rt = runtime();
    let server = serve(&rt, SiteOptions::default());
    let url = server.url();
    rt.block_on(async {
        let mut flood = Vec::new();
        let mut tok = String::new();
        for i in 0..100u64 {
            if i % 8 == 0 {
                tok = token(&url, GROUP).await;
            }
            flood.push(raw_with(&url, &tok).await.unwrap());
        }
        // All at once, so that each car's doors open on its floor's fifty.
        for (i, ws) in flood.iter_mut().enumerate() {
            let (from, to) = if i % 2 == 0 { (1000, 8000) } else { (8000, 1000) };
            ws.send(Message::Text(call(i as u64 + 1, from, to).to_string().into())).await.unwrap();
        }
        for ws in &mut flood {
            let Some(Ok(Message::Text(t))) = ws.next().await else { panic!("no answer to a flood call") };
            assert!(t.contains("\"statusCode\":201"), "{t}");
        }
        // Both cars stand at their floors with the flood boarding (2 s of doors opening).
        tokio::time::sleep(Duration::from_secs_f64(4.0 / SPEED)).await;
        let mut good = raw(&url, GROUP).await.unwrap();
        session(&mut good).await;
        let sid = call_id(&ask(&mut good, call(500, 1000, 8000)).await);
        let topics = vec![format!("call_state/{sid}/+")];
        good.send(Message::Text(monitor("m", &topics).to_string().into())).await.unwrap();
        let mut states = Vec::new();
        let end = Instant::now() + Duration::from_secs_f64(300.0 / SPEED);
        while Instant::now() < end {
            let Ok(Some(Ok(Message::Text(t)))) = tokio::time::timeout(Duration::from_secs(1), good.next()).await else {
                continue;
            };
            let v: Value = serde_json::from_str(&t).unwrap();
            if let Some(st) = v["data"]["state"].as_str().filter(|_| v["subtopic"].is_string()) {
                states.push(st.to_string());
                if st == "served" || st == "cancelled" {
                    break;
                }
            }
        }
        assert_eq!(states.last().map(String::as_str), Some("served"), "{states:?}");
        drop(flood);
    });
    rt.block_on(server.shutdown());
}

/// A client that subscribes again to its call's states on every event it receives, as
/// KONE's published example client does: each subscription is acknowledged without the
/// states it already heard, so the call advances and is served, each state heard once.
#[test]
fn a_client_subscribing_again_on_every_event_is_served_and_hears_each_state_once() {
    let rt = runtime();
    let server = serve(&rt, SiteOptions::default());
    let url = server.url();
    rt.block_on(async {
        let mut ws = raw(&url, GROUP).await.unwrap();
        session(&mut ws).await;
        let sid = call_id(&ask(&mut ws, call(1, 3000, 7000)).await);
        let topics = vec![format!("call_state/{sid}/+")];
        let mut n = 0;
        let mut states = Vec::new();
        ws.send(Message::Text(monitor("m0", &topics).to_string().into())).await.unwrap();
        let end = Instant::now() + Duration::from_secs(20);
        while Instant::now() < end && states.last().is_none_or(|s| s != "served") {
            let Ok(Some(Ok(Message::Text(t)))) = tokio::time::timeout(Duration::from_secs(1), ws.next()).await else {
                continue;
            };
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["data"]["session_id"].as_u64() == Some(sid) {
                if v["subtopic"].is_string() {
                    states.push(v["data"]["state"].as_str().unwrap().to_string());
                }
                n += 1;
                ws.send(Message::Text(monitor(&format!("m{n}"), &topics).to_string().into())).await.unwrap();
            }
        }
        assert_eq!(states, ["being_allocated", "fixed", "being_served", "served_soon", "served"]);
    });
    rt.block_on(server.shutdown());
}

#[test]
fn sockets_that_never_finish_their_headers_are_cut_off_and_a_good_client_is_served() {
    let rt = runtime();
    let http = storey_net::Limits { header_timeout: Duration::from_millis(500), ..storey_net::Limits::default() };
    let options = ServerOptions { http, ..options(SiteOptions::default()) };
    let server: Server<Sim> = rt.block_on(Server::start(quiet_b(), options, "127.0.0.1:0".parse().unwrap())).unwrap();
    let addr = server.addr();
    let url = server.url();
    rt.block_on(async {
        let started = Instant::now();
        let head = b"GET /stream-v2?accessToken=x HTTP/1.1\r\nhost: x\r\n";
        let mut slow = storey_net::probe::half_open(addr, 200, head).await.unwrap();
        // A good client while they are held.
        let mut good = raw(&url, GROUP).await.unwrap();
        assert_eq!(status(&ask(&mut good, ping("p")).await), 201);
        let open = storey_net::probe::first_still_open(&mut slow, Duration::from_secs(5)).await;
        assert_eq!(open, None, "a half-open socket still held");
        assert!(started.elapsed() < Duration::from_secs(4), "{:?}", started.elapsed());
    });
    rt.block_on(server.shutdown());
}
