//! `storey center` as a child process on an ephemeral loopback port with a real database
//! file: the operator API (and its refusals), a tour by `storey center demo-robot` with one
//! recipient answering through their link and one absent, the robot link's refusals and
//! deduplication, and the state surviving a restart.

mod common;
use common::{Proc, storey};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;
use tokio_tungstenite::tungstenite;

const OP: &str = "operator-token-for-tests";

/// Starts the center; returns it, its URL and its stdout lines (notices arrive there).
fn center(db: &std::path::Path) -> (Proc, String, mpsc::Receiver<String>) {
    center_on(db, "127.0.0.1:0")
}

fn center_on(db: &std::path::Path, listen: &str) -> (Proc, String, mpsc::Receiver<String>) {
    center_with(db, listen, &[])
}

fn center_with(db: &std::path::Path, listen: &str, extra: &[&str]) -> (Proc, String, mpsc::Receiver<String>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_storey"))
        .args(["center", "--db", db.to_str().unwrap(), "--listen", listen, "--absent-timeout", "3"])
        .args(extra)
        .env("STOREY_OPERATOR_TOKEN", OP)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("storey center starts");
    let out = BufReader::new(child.stdout.take().unwrap());
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for l in out.lines().map_while(Result::ok) {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    let first = rx.recv_timeout(Duration::from_secs(10)).expect("the banner");
    let url = first.split_whitespace().find(|w| w.starts_with("http://")).unwrap().to_string();
    (Proc(child), url, rx)
}

fn http(method: &str, url: &str, token: Option<&str>, body: &str) -> (u16, serde_json::Value) {
    let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
    let auth = token.map(|t| format!("Bearer {t}"));
    let mut r = match method {
        "GET" => {
            let mut q = agent.get(url);
            if let Some(a) = &auth {
                q = q.header("Authorization", a);
            }
            q.call().unwrap()
        }
        _ => {
            let mut q = agent.post(url);
            if let Some(a) = &auth {
                q = q.header("Authorization", a);
            }
            q.send(body).unwrap()
        }
    };
    let text = r.body_mut().read_to_string().unwrap_or_default();
    (r.status().as_u16(), serde_json::from_str(&text).unwrap_or(serde_json::Value::String(text)))
}

fn raw_text(method: &str, url: &str) -> (u16, String) {
    let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
    let mut r = if method == "GET" { agent.get(url).call().unwrap() } else { agent.post(url).send("").unwrap() };
    (r.status().as_u16(), r.body_mut().read_to_string().unwrap_or_default())
}

#[test]
fn a_tour_through_the_center_with_one_recipient_answering_and_one_absent() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("center.sqlite");
    let (proc_, url, lines) = center(&db);
    let api = |p: &str| format!("{url}/api/{p}");

    // The operator API, and what it refuses.
    assert_eq!(http("GET", &api("parcels"), None, "").0, 401);
    assert_eq!(http("GET", &api("parcels"), Some("wrong-token-of-same-size"), "").0, 401);
    let (s, kim) = http("POST", &api("recipients"), Some(OP), r#"{"name":"Kim","room":"704","contact":"+82-10-1"}"#);
    assert_eq!(s, 201, "{kim}");
    let (s, e) = http("POST", &api("recipients"), Some(OP), r#"{"name":"Kim","room":"7 04","contact":"x"}"#);
    assert_eq!(s, 400, "{e}");
    assert_eq!(http("POST", &api("recipients"), Some(OP), "{not json").0, 400);
    assert_eq!(http("POST", &api("parcels"), Some(OP), r#"{"id":"P1","recipient":1}"#).0, 201);
    assert_eq!(http("POST", &api("parcels"), Some(OP), r#"{"id":"P1","recipient":1}"#).0, 409);
    assert_eq!(http("POST", &api("parcels"), Some(OP), r#"{"id":"P9","recipient":42}"#).0, 404);
    let csv = "parcel_id,name,room,contact\nP2,Lee,405,+82-10-2\nP3,Lee,405,+82-10-2\nP4,bad line\n";
    let (s, r) = http("POST", &api("parcels/import"), Some(OP), csv);
    assert_eq!((s, r["created"].as_i64()), (422, Some(2)), "{r}");
    assert_eq!(r["errors"][0]["line"], 4, "{r}");
    // P3 is cancelled before the tour (and cannot be cancelled twice).
    assert_eq!(http("POST", &api("parcels/P3/cancel"), Some(OP), "").0, 200);
    assert_eq!(http("POST", &api("parcels/P3/cancel"), Some(OP), "").0, 409);
    let (s, robot) = http("POST", &api("robots"), Some(OP), r#"{"id":"r1"}"#);
    assert_eq!(s, 201);
    let token = robot["token"].as_str().unwrap().to_string();

    // The robot link refuses a wrong token and a first message that is not hello.
    let ws = format!("ws{}/robot", url.strip_prefix("http").unwrap());
    let (mut sock, _) = tungstenite::connect(&ws).unwrap();
    sock.send(tungstenite::Message::Text(r#"{"robot":"r1","seq":0,"type":"hello","token":"nope"}"#.into())).unwrap();
    assert!(sock.read().unwrap().to_text().unwrap().contains("\"status\":401"));
    let (mut sock, _) = tungstenite::connect(&ws).unwrap();
    sock.send(tungstenite::Message::Text(r#"{"robot":"r1","seq":1,"type":"departure"}"#.into())).unwrap();
    assert!(sock.read().unwrap().to_text().unwrap().contains("\"status\":400"));

    // The scripted robot's tour: P1 to 704 (Kim answers), P2 to 405 (Lee does not).
    let robot = Proc(
        Command::new(env!("CARGO_BIN_EXE_storey"))
            .args(["center", "demo-robot", "--url", &url, "--token", &token, "--drive", "0.5"])
            .stdout(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let mut answered = 0;
    let end = std::time::Instant::now() + Duration::from_secs(30);
    while answered < 2 && std::time::Instant::now() < end {
        let Ok(l) = lines.recv_timeout(Duration::from_secs(1)) else { continue };
        let Some(n) = l.strip_prefix("notice: ") else { continue };
        let v: serde_json::Value = serde_json::from_str(n).unwrap();
        let link = v["link"].as_str().unwrap().to_string();
        answered += 1;
        let (s, page) = raw_text("GET", &link);
        assert_eq!(s, 200);
        if v["parcel"] == "P1" {
            assert!(page.contains("I'm at the door"), "{page}");
            let (s, ok) = raw_text("POST", &format!("{link}/here"));
            assert_eq!(s, 200, "{ok}");
            // A second use of the same link is refused.
            assert_eq!(raw_text("POST", &format!("{link}/here")).0, 403);
        }
    }
    assert_eq!(answered, 2);
    let mut robot = robot;
    let status = robot.0.wait().unwrap();
    assert!(status.success());
    let (_, parcels) = http("GET", &api("parcels"), Some(OP), "");
    let state = |id: &str| parcels.as_array().unwrap().iter().find(|p| p["id"] == id).unwrap()["state"].clone();
    assert_eq!((state("P1"), state("P2"), state("P3")), ("delivered".into(), "returned".into(), "cancelled".into()));
    let (_, audit) = http("GET", &api("audit"), Some(OP), "");
    let causes: Vec<&str> = audit.as_array().unwrap().iter().map(|a| a["cause"].as_str().unwrap()).collect();
    assert!(causes.contains(&"recipient: at the door") && causes.contains(&"absent timeout"), "{causes:?}");
    let (_, outbox) = http("GET", &api("outbox"), Some(OP), "");
    assert!(outbox.as_array().unwrap().iter().all(|o| o["state"] == "sent"), "{outbox}");

    // A resent message is acknowledged as a duplicate; another robot's id on this link is refused.
    let (mut sock, _) = tungstenite::connect(&ws).unwrap();
    sock.send(tungstenite::Message::Text(
        format!(r#"{{"robot":"r1","seq":0,"type":"hello","token":"{token}"}}"#).into(),
    ))
    .unwrap();
    let welcome: serde_json::Value = serde_json::from_str(sock.read().unwrap().to_text().unwrap()).unwrap();
    let last = welcome["last_seq"].as_u64().unwrap();
    assert!(last >= 4, "{welcome}");
    sock.send(tungstenite::Message::Text(format!(r#"{{"robot":"r1","seq":{last},"type":"departure"}}"#).into()))
        .unwrap();
    let ack: serde_json::Value = serde_json::from_str(sock.read().unwrap().to_text().unwrap()).unwrap();
    assert_eq!((ack["type"].as_str(), ack["duplicate"].as_bool()), (Some("ack"), Some(true)), "{ack}");
    sock.send(tungstenite::Message::Text(r#"{"robot":"r2","seq":99,"type":"departure"}"#.into())).unwrap();
    assert!(sock.read().unwrap().to_text().unwrap().contains("\"status\":403"));

    // Restarted on the same file: everything is still there.
    drop(proc_);
    let (_p2, url2, _) = center(&db);
    let (_, again) = http("GET", &format!("{url2}/api/parcels"), Some(OP), "");
    assert_eq!(again, parcels);
}

#[test]
fn bad_center_arguments_exit_1() {
    let o = storey(&["center", "--db", "/nonexistent-dir/x.sqlite", "--listen", "127.0.0.1:0"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent-dir/x.sqlite"));
    let o = storey(&["center", "--absent-timeout", "0"]);
    assert_eq!(o.status.code(), Some(1));
}

/// The issue's reliability test: a tour by the scripted robot while the center is killed
/// (SIGKILL) and restarted on the same database four times. Every parcel ends delivered or
/// returned; none is lost or delivered twice; each parcel's audited life is a legal path.
#[test]
fn kill_9_during_a_tour_loses_no_acknowledged_state() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("center.sqlite");
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let listen = format!("127.0.0.1:{port}");
    let (mut proc_, url, mut lines) = center_on(&db, &listen);
    let api = |p: &str| format!("{url}/api/{p}");
    for i in 1..=6 {
        let (s, r) = http(
            "POST",
            &api("recipients"),
            Some(OP),
            &format!(r#"{{"name":"R{i}","room":"{i}01","contact":"c{i}"}}"#),
        );
        assert_eq!(s, 201, "{r}");
        assert_eq!(http("POST", &api("parcels"), Some(OP), &format!(r#"{{"id":"P{i}","recipient":{i}}}"#)).0, 201);
    }
    let (_, robot) = http("POST", &api("robots"), Some(OP), r#"{"id":"r1"}"#);
    let token = robot["token"].as_str().unwrap().to_string();
    // The center's box holds 4: the robot's first tour takes P1-P4.
    let mut robot = Proc(
        Command::new(env!("CARGO_BIN_EXE_storey"))
            .args(["center", "demo-robot", "--url", &url, "--token", &token, "--drive", "0.8"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let start = std::time::Instant::now();
    let kills = [1.0, 2.5, 4.0, 5.5];
    let mut killed = 0;
    let mut answered = std::collections::BTreeSet::new();
    let done = loop {
        assert!(start.elapsed() < Duration::from_secs(120), "the tour did not end within 120 s");
        if let Some(status) = robot.0.try_wait().unwrap() {
            break status;
        }
        if killed < kills.len() && start.elapsed().as_secs_f64() > kills[killed] {
            drop(proc_);
            killed += 1;
            (proc_, _, lines) = center_on(&db, &listen);
        }
        let Ok(l) = lines.recv_timeout(Duration::from_millis(100)) else { continue };
        let Some(n) = l.strip_prefix("notice: ") else { continue };
        let v: serde_json::Value = serde_json::from_str(n).unwrap();
        let parcel = v["parcel"].as_str().unwrap().to_string();
        // Odd parcels' recipients answer (when the center is up); even ones never do.
        let odd = parcel.trim_start_matches('P').parse::<u32>().unwrap() % 2 == 1;
        if odd && answered.insert(parcel) {
            let _ = raw_text("POST", &format!("{}/here", v["link"].as_str().unwrap()));
        }
    };
    assert!(done.success(), "the scripted robot failed");
    assert_eq!(killed, kills.len());
    let (_, parcels) = http("GET", &api("parcels"), Some(OP), "");
    let (_, audit) = http("GET", &api("audit"), Some(OP), "");
    for p in parcels.as_array().unwrap() {
        let id = p["id"].as_str().unwrap();
        let toured = id <= "P4";
        let want: &[&str] = if toured { &["delivered", "returned"] } else { &["received"] };
        assert!(want.contains(&p["state"].as_str().unwrap()), "{p}");
        let life: Vec<&str> = audit
            .as_array()
            .unwrap()
            .iter()
            .filter(|a| a["entity"] == "parcel" && a["entity_id"] == id)
            .map(|a| a["to"].as_str().unwrap())
            .collect();
        // A legal path, each state once: no duplicate transition survived a crash.
        let mut seen = std::collections::BTreeSet::new();
        assert!(life.iter().all(|s| seen.insert(*s)), "{id}: {life:?}");
        let legal: &[&[&str]] = &[
            &["received"],
            &["received", "loaded", "en_route", "arrived", "delivered"],
            &["received", "loaded", "en_route", "arrived", "absent", "returned"],
        ];
        assert!(legal.contains(&life.as_slice()), "{id}: {life:?}");
    }
}

/// `/openapi.json` describes the operator API the server really serves: every `/api`
/// operation answers with a status the document lists, and each listing's items carry
/// the properties its schema requires.
#[test]
fn the_openapi_document_matches_the_server() {
    let dir = tempfile::tempdir().unwrap();
    let (_c, url, _) = center(&dir.path().join("c.sqlite"));
    http("POST", &format!("{url}/api/recipients"), Some(OP), r#"{"name":"Kim","room":"704","contact":"x"}"#);
    http("POST", &format!("{url}/api/parcels"), Some(OP), r#"{"id":"P1","recipient":1}"#);
    http("POST", &format!("{url}/api/robots"), Some(OP), r#"{"id":"r1"}"#);
    let (s, doc) = http("GET", &format!("{url}/openapi.json"), None, "");
    assert_eq!(s, 200);
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."), "{doc}");
    let schemas = &doc["components"]["schemas"];
    let mut ops = 0;
    for (path, item) in doc["paths"].as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            ops += 1;
            let concrete = path.replace("{id}", "nope");
            let body = if concrete.ends_with("import") { "nope,x" } else { "{}" };
            let (status, reply) = http(&method.to_uppercase(), &format!("{url}{concrete}"), Some(OP), body);
            let documented = &op["responses"][status.to_string()];
            assert!(documented.is_object(), "{method} {path}: status {status} is not in the document ({reply})");
            // Listings: every item has what its schema requires.
            if method == "get"
                && let Some(r) = documented["content"]["application/json"]["schema"]["items"]["$ref"].as_str()
            {
                let name = r.rsplit('/').next().unwrap();
                let required = schemas[name]["required"].as_array().cloned().unwrap_or_default();
                for item in reply.as_array().unwrap_or(&Vec::new()) {
                    for f in &required {
                        assert!(item.get(f.as_str().unwrap()).is_some(), "{path}: {item} lacks `{f}` ({name})");
                    }
                }
            }
            // Without the token: 401, documented too.
            let (s, _) = http(&method.to_uppercase(), &format!("{url}{concrete}"), None, body);
            assert_eq!(s, 401, "{method} {path}");
            assert!(op["responses"]["401"].is_object(), "{method} {path}");
        }
    }
    assert!(ops >= 11, "{ops} operations");
}

/// With a map (building A, surveyed): rooms are checked against it, the tour comes in the
/// order `storey route order` plans for the same rooms, and each floor has a plan.
#[test]
fn with_a_map_rooms_are_checked_and_tours_follow_the_planned_order() {
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("a");
    assert!(storey(&["sim", "survey", "--building", "A", "--out", map.to_str().unwrap()]).status.success());
    let m = map.to_str().unwrap();
    let (_c, url, _) = center_with(&dir.path().join("c.sqlite"), "127.0.0.1:0", &["--map", m, "--station", "101"]);
    let api = |p: &str| format!("{url}/api/{p}");
    let rooms = ["305", "203", "302", "106"];
    for (i, r) in rooms.iter().enumerate() {
        let (s, e) =
            http("POST", &api("recipients"), Some(OP), &format!(r#"{{"name":"N{i}","room":"{r}","contact":"c"}}"#));
        assert_eq!(s, 201, "{e}");
        assert_eq!(
            http("POST", &api("parcels"), Some(OP), &format!(r#"{{"id":"P{i}","recipient":{}}}"#, i + 1)).0,
            201
        );
    }
    let (s, e) = http("POST", &api("recipients"), Some(OP), r#"{"name":"X","room":"999","contact":"c"}"#);
    assert_eq!(s, 400);
    assert!(e["error"].as_str().unwrap().contains("not in the building's map"), "{e}");
    let (_, robot) = http("POST", &api("robots"), Some(OP), r#"{"id":"r1"}"#);
    let token = robot["token"].as_str().unwrap();
    let ws = format!("ws{}/robot", url.strip_prefix("http").unwrap());
    let (mut sock, _) = tungstenite::connect(&ws).unwrap();
    let hello = format!(r#"{{"robot":"r1","seq":0,"type":"hello","token":"{token}"}}"#);
    sock.send(tungstenite::Message::Text(hello.into())).unwrap();
    sock.send(tungstenite::Message::Text(r#"{"robot":"r1","seq":1,"type":"departure"}"#.into())).unwrap();
    let tour = loop {
        let v: serde_json::Value = serde_json::from_str(sock.read().unwrap().to_text().unwrap()).unwrap();
        if v["type"] == "tour" {
            break v;
        }
    };
    let got: Vec<&str> = tour["stops"].as_array().unwrap().iter().map(|s| s["room"].as_str().unwrap()).collect();
    let o = storey(&["route", "order", "--map", m, "--start", "101", "--rooms", &rooms.join(","), "--json"]);
    let planned: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let want: Vec<&str> = planned["order"].as_array().unwrap().iter().map(|r| r.as_str().unwrap()).collect();
    assert_eq!(got, want);
    let (_, st) = http("GET", &api("state"), Some(OP), "");
    assert_eq!(st["plans"].as_array().unwrap().len(), 3, "one plan per floor");
    let (s, _) = raw_text("GET", &format!("{url}/plans/2?token={OP}"));
    assert_eq!(s, 200);
}

/// Bad input of every kind is a 4xx (or, on the robot link, a refusal or a close), never a
/// 500, and the center goes on serving.
#[test]
fn bad_input_is_a_4xx_never_a_500() {
    let dir = tempfile::tempdir().unwrap();
    let (_c, url, _) = center(&dir.path().join("c.sqlite"));
    let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
    let post = |path: &str, body: &[u8]| -> u16 {
        agent
            .post(&format!("{url}{path}"))
            .header("Authorization", &format!("Bearer {OP}"))
            .send(body)
            .unwrap()
            .status()
            .as_u16()
    };
    assert_eq!(
        post("/api/recipients", b"{\"name\":\"\xff\xfe\",\"room\":\"1\",\"contact\":\"x\"}"),
        400,
        "invalid UTF-8"
    );
    assert_eq!(post("/api/recipients", &vec![b' '; 300 * 1024]), 413, "oversize body");
    assert_eq!(post("/api/parcels", br#"{"id":"P1","recipient":"one"}"#), 400, "wrong type");
    assert_eq!(post("/api/parcels", br#"[]"#), 400, "not an object");
    assert_eq!(
        post("/api/parcels", format!(r#"{{"id":"{}","recipient":1}}"#, "p".repeat(65)).as_bytes()),
        400,
        "long id"
    );
    assert_eq!(post("/api/robots", br#"{"id":"r 1"}"#), 400, "bad robot id");
    assert_eq!(post("/api/nowhere", b"{}"), 404);
    assert_eq!(http("GET", &format!("{url}/api/audit?after=abc"), Some(OP), "").0, 400);
    assert_eq!(raw_text("GET", &format!("{url}/r/not-a-token")).0, 404);
    assert_eq!(raw_text("POST", &format!("{url}/r/{}/here", "0".repeat(32))).0, 403);
    assert_eq!(raw_text("GET", &format!("{url}/dashboard")).0, 401);

    // The robot link: unknown message types, missing fields and oversize frames.
    let (_, robot) = http("POST", &format!("{url}/api/robots"), Some(OP), r#"{"id":"r1"}"#);
    let token = robot["token"].as_str().unwrap();
    let ws = format!("ws{}/robot", url.strip_prefix("http").unwrap());
    let (mut sock, _) = tungstenite::connect(&ws).unwrap();
    sock.send(tungstenite::Message::Text(
        format!(r#"{{"robot":"r1","seq":0,"type":"hello","token":"{token}"}}"#).into(),
    ))
    .unwrap();
    let _welcome = sock.read().unwrap();
    for bad in [
        r#"{"robot":"r1","seq":1,"type":"teleport"}"#,
        r#"{"robot":"r1","type":"departure"}"#,
        "not json",
        r#"{"robot":"r1","seq":2,"type":"position","floor":"1","x":1e999,"y":0,"yaw":0,"battery":null,"state":"driving"}"#,
    ] {
        sock.send(tungstenite::Message::Text(bad.into())).unwrap();
        let v: serde_json::Value = serde_json::from_str(sock.read().unwrap().to_text().unwrap()).unwrap();
        assert_eq!(v["type"], "refused", "{bad}: {v}");
        assert_eq!(v["status"], 400, "{bad}: {v}");
    }
    sock.send(tungstenite::Message::Text("x".repeat(100 * 1024).into())).unwrap();
    let closed = (0..3).any(|_| !matches!(sock.read(), Ok(tungstenite::Message::Text(_))));
    assert!(closed, "an oversize frame closes the link");
    // Still serving.
    assert_eq!(http("GET", &format!("{url}/api/parcels"), Some(OP), "").0, 200);
}

/// Without `STOREY_OPERATOR_TOKEN` the operator token is made at the first start, printed
/// once, and kept (as its hash) for the next starts.
#[test]
fn the_operator_token_is_made_at_the_first_start_and_kept() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("c.sqlite");
    let start = || {
        let mut child = Command::new(env!("CARGO_BIN_EXE_storey"))
            .args(["center", "--db", db.to_str().unwrap(), "--listen", "127.0.0.1:0"])
            .env_remove("STOREY_OPERATOR_TOKEN")
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let (mut a, mut b) = (String::new(), String::new());
        out.read_line(&mut a).unwrap();
        out.read_line(&mut b).unwrap();
        let url = a.split_whitespace().find(|w| w.starts_with("http://")).unwrap().to_string();
        (Proc(child), url, b, out)
    };
    let (p1, url, line, _o1) = start();
    assert!(line.contains("made now"), "{line}");
    let token = line.split_whitespace().nth(2).unwrap().to_string();
    assert_eq!(http("GET", &format!("{url}/api/parcels"), Some(&token), "").0, 200);
    drop(p1);
    let (_p2, url, line, _o2) = start();
    assert!(line.contains("printed at the first start"), "{line}");
    assert!(!line.contains(&token));
    assert_eq!(http("GET", &format!("{url}/api/parcels"), Some(&token), "").0, 200);
    assert_eq!(http("GET", &format!("{url}/api/parcels"), Some("some-other-token-123"), "").0, 401);
}
