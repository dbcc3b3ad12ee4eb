//! The outbox and the webhook notifier over real HTTP on loopback: a gateway that fails
//! twice and then accepts gets the notice on the third attempt, after the backoff; one that
//! always fails leaves the message `failed` after the configured attempts, with its error.

use std::io::{Read, Write};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use storey_center::center::{AsGiven, Center, CenterOptions};
use storey_center::link::{Envelope, RobotMsg};
use storey_center::server::{CenterServer, Webhook};
use storey_center::store::{OutboxEntry, SqliteStore};

/// A one-thread HTTP gateway answering `500` to the first `fail` requests, then `200`;
/// returns its URL and the (arrival time, body) of every request.
/// Requests a gateway received: (arrival, body).
type Seen = Arc<Mutex<Vec<(Instant, String)>>>;

fn gateway(fail: usize) -> (String, Seen) {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/sms", l.local_addr().unwrap());
    let seen = Arc::new(Mutex::new(Vec::new()));
    let log = seen.clone();
    std::thread::spawn(move || {
        for (n, s) in l.incoming().enumerate() {
            let Ok(mut s) = s else { continue };
            let mut buf = vec![0u8; 64 * 1024];
            let mut got = Vec::new();
            // Read the head and the body (Content-Length).
            loop {
                let k = s.read(&mut buf).unwrap_or(0);
                if k == 0 {
                    break;
                }
                got.extend_from_slice(&buf[..k]);
                let text = String::from_utf8_lossy(&got);
                if let Some(h) = text.find("\r\n\r\n") {
                    let len = text[..h]
                        .lines()
                        .find_map(|l| {
                            l.to_ascii_lowercase()
                                .strip_prefix("content-length:")
                                .map(|v| v.trim().parse::<usize>().unwrap_or(0))
                        })
                        .unwrap_or(0);
                    if got.len() >= h + 4 + len {
                        log.lock().unwrap().push((Instant::now(), text[h + 4..].to_string()));
                        break;
                    }
                }
            }
            let status = if n < fail { "500 Internal Server Error" } else { "200 OK" };
            let _ = write!(s, "HTTP/1.1 {status}\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
        }
    });
    (url, seen)
}

fn run(fail: usize, attempts: u32) -> (Vec<(Instant, String)>, OutboxEntry) {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let (url, seen) = gateway(fail);
    let options = CenterOptions { notify_attempts: attempts, notify_backoff_s: 0.3, ..CenterOptions::default() };
    let mut c = Center::new(Box::new(SqliteStore::memory().unwrap()), options, Box::new(AsGiven)).unwrap();
    let r = c.add_recipient("Kim", "704", "+82-10-1", 0.0).unwrap();
    c.add_parcel("P1", r, 0.0).unwrap();
    c.add_robot("r1", "t", 0.0).unwrap();
    let now = || std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64();
    c.robot_message(&Envelope { robot: "r1".into(), seq: 1, msg: RobotMsg::Departure }, now()).unwrap();
    c.robot_message(&Envelope { robot: "r1".into(), seq: 2, msg: RobotMsg::Arrived { parcel: "P1".into() } }, now())
        .unwrap();
    let server = rt
        .block_on(CenterServer::start(
            c,
            &storey_center::center::hash_token("operator-token-0123"),
            Arc::new(Webhook { url }),
            Vec::new(),
            "127.0.0.1:0".parse().unwrap(),
        ))
        .unwrap();
    let api = format!("{}/api/outbox", server.url());
    let end = Instant::now() + Duration::from_secs(15);
    let entry = loop {
        let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
        let mut r = agent.get(&api).header("Authorization", "Bearer operator-token-0123").call().unwrap();
        let v: Vec<OutboxEntry> = serde_json::from_str(&r.body_mut().read_to_string().unwrap()).unwrap();
        if v[0].state != "pending" || Instant::now() > end {
            break v[0].clone();
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    rt.block_on(server.shutdown());
    let got = seen.lock().unwrap().clone();
    (got, entry)
}

#[test]
fn a_failing_gateway_is_retried_with_backoff_until_it_accepts() {
    let (seen, entry) = run(2, 8);
    assert_eq!(entry.state, "sent", "{entry:?}");
    assert_eq!(entry.attempts, 3);
    assert_eq!(seen.len(), 3);
    // Backoff 0.3 s then 0.6 s (the housekeeping tick is 0.25 s).
    let gaps: Vec<f64> = seen.windows(2).map(|w| (w[1].0 - w[0].0).as_secs_f64()).collect();
    assert!(gaps[0] >= 0.29 && gaps[0] < 0.3 + 0.6, "{gaps:?}");
    assert!(gaps[1] >= 0.59 && gaps[1] < 0.6 + 0.6, "{gaps:?}");
    // The gateway got the notice: who, what, and the recipient's link.
    let v: serde_json::Value = serde_json::from_str(&seen[2].1).unwrap();
    assert_eq!(v["to"], "+82-10-1");
    assert!(v["link"].as_str().unwrap().contains("/r/"), "{v}");
    // Once sent, the outbox keeps no link token (only the links table's hash).
    let token = v["link"].as_str().unwrap().rsplit('/').next().unwrap();
    assert!(!entry.body.contains(token) && entry.body.contains("/r/redacted"), "{}", entry.body);
}

#[test]
fn a_gateway_that_never_accepts_leaves_the_notice_failed_with_its_error() {
    let (seen, entry) = run(usize::MAX, 3);
    assert_eq!((entry.state.as_str(), entry.attempts, seen.len()), ("failed", 3, 3), "{entry:?}");
    assert!(entry.error.unwrap().contains("HTTP 500"));
}
