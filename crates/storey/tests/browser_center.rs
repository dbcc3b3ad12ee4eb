//! The dashboard and the recipient page in a real headless Chromium (Debian's `chromium`
//! and `chromium-driver`), driven over the W3C WebDriver protocol: the dashboard goes
//! live, a scripted robot moves on its plan, the recipient opens their link and presses
//! "I'm at the door", the parcel shows delivered, and the link is refused a second time.
//! A screenshot of the dashboard is saved under the target folder.
//!
//! Without `chromium` and `chromedriver` on the PATH the test says so and passes, unless
//! `STOREY_REQUIRE_CHROMIUM=1` (CI, whose `.ci/run` installs both).

mod common;
use common::Proc;
use serde_json::{Value, json};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const OP: &str = "operator-token-for-browser";

/// A minimal W3C WebDriver client (the handful of commands this test needs).
struct Driver {
    base: String,
    agent: ureq::Agent,
}

impl Drop for Driver {
    /// Ends the session (and its browser) even when an assertion failed.
    fn drop(&mut self) {
        let _ = self.agent.delete(&self.base).call();
    }
}

impl Driver {
    fn call(&self, method: &str, path: &str, body: Option<Value>) -> Value {
        let url = format!("{}{path}", self.base);
        let mut r = match (method, body) {
            ("GET", _) => self.agent.get(&url).call().unwrap(),
            (_, b) => self
                .agent
                .post(&url)
                .header("Content-Type", "application/json")
                .send(b.unwrap_or(json!({})).to_string())
                .unwrap(),
        };
        let v: Value = serde_json::from_str(&r.body_mut().read_to_string().unwrap()).unwrap_or(Value::Null);
        v["value"].clone()
    }

    fn goto(&self, url: &str) {
        self.call("POST", "/url", Some(json!({ "url": url })));
    }

    fn find(&self, css: &str) -> Option<String> {
        let v = self.call("POST", "/element", Some(json!({ "using": "css selector", "value": css })));
        // The W3C element reference (an error object when there is no such element).
        v.get("element-6066-11e4-a52e-4f735466cecf")?.as_str().map(str::to_string)
    }

    fn text(&self, css: &str) -> Option<String> {
        let e = self.find(css)?;
        self.call("GET", &format!("/element/{e}/text"), None).as_str().map(str::to_string)
    }

    fn attr(&self, css: &str, name: &str) -> Option<String> {
        let e = self.find(css)?;
        self.call("GET", &format!("/element/{e}/attribute/{name}"), None).as_str().map(str::to_string)
    }

    fn click(&self, css: &str) -> bool {
        let Some(e) = self.find(css) else { return false };
        self.call("POST", &format!("/element/{e}/click"), None);
        true
    }

    /// Waits (at most `secs`) until `f` gives something.
    fn until<T>(&self, secs: f64, mut f: impl FnMut(&Driver) -> Option<T>) -> Option<T> {
        let end = Instant::now() + Duration::from_secs_f64(secs);
        while Instant::now() < end {
            if let Some(v) = f(self) {
                return Some(v);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        None
    }
}

fn have(cmd: &str) -> bool {
    Command::new(cmd).arg("--version").stdout(Stdio::null()).stderr(Stdio::null()).status().is_ok_and(|s| s.success())
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn api(method: &str, url: &str, body: &str) -> Value {
    let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
    let auth = format!("Bearer {OP}");
    let mut r = if method == "GET" {
        agent.get(url).header("Authorization", &auth).call().unwrap()
    } else {
        agent.post(url).header("Authorization", &auth).send(body).unwrap()
    };
    serde_json::from_str(&r.body_mut().read_to_string().unwrap()).unwrap_or(Value::Null)
}

#[test]
fn dashboard_and_recipient_page_in_headless_chromium() {
    if !(have("chromium") && have("chromedriver")) {
        assert!(
            std::env::var("STOREY_REQUIRE_CHROMIUM").is_err(),
            "STOREY_REQUIRE_CHROMIUM=1 but chromium or chromedriver is missing"
        );
        eprintln!("skipped: chromium and chromedriver (Debian packages) are needed");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut center = Command::new(env!("CARGO_BIN_EXE_storey"))
        .args(["center", "--db", dir.path().join("c.sqlite").to_str().unwrap(), "--listen", "127.0.0.1:0"])
        .env("STOREY_OPERATOR_TOKEN", OP)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let (tx, lines) = std::sync::mpsc::channel::<String>();
    let out = BufReader::new(center.stdout.take().unwrap());
    std::thread::spawn(move || out.lines().map_while(Result::ok).for_each(|l| drop(tx.send(l))));
    let _center = Proc(center);
    let banner = lines.recv_timeout(Duration::from_secs(10)).unwrap();
    let url = banner.split_whitespace().find(|w| w.starts_with("http://")).unwrap().to_string();
    api("POST", &format!("{url}/api/recipients"), r#"{"name":"Kim","room":"704","contact":"+82-10-1"}"#);
    api("POST", &format!("{url}/api/parcels"), r#"{"id":"P1","recipient":1}"#);
    let token = api("POST", &format!("{url}/api/robots"), r#"{"id":"r1"}"#)["token"].as_str().unwrap().to_string();

    let port = free_port();
    let _driver = Proc(
        Command::new("chromedriver")
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
    let base = format!("http://127.0.0.1:{port}");
    let profile = dir.path().join("profile");
    let caps = json!({ "capabilities": { "alwaysMatch": { "browserName": "chrome", "goog:chromeOptions": {
        "binary": "/usr/bin/chromium",
        "args": ["--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--disable-quic",
                 "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 format!("--user-data-dir={}", profile.display()), "--window-size=1200,1400"] } } } });
    let mut session = None;
    let end = Instant::now() + Duration::from_secs(20);
    while session.is_none() && Instant::now() < end {
        if let Ok(mut r) =
            agent.post(&format!("{base}/session")).header("Content-Type", "application/json").send(caps.to_string())
        {
            let v: Value =
                serde_json::from_str(&r.body_mut().read_to_string().unwrap_or_default()).unwrap_or(Value::Null);
            session = v["value"]["sessionId"].as_str().map(str::to_string);
        }
        if session.is_none() {
            std::thread::sleep(Duration::from_millis(200));
        }
    }
    let session = session.expect("a WebDriver session");
    let d = Driver { base: format!("{base}/session/{session}"), agent };

    // The dashboard goes live and lists the parcel.
    let dash = format!("{url}/dashboard?token={OP}");
    d.goto(&dash);
    assert_eq!(d.until(10.0, |d| d.text("#status").filter(|t| t == "live")).as_deref(), Some("live"));
    assert!(d.until(5.0, |d| d.text("#parcels tbody tr[data-id=P1]")).is_some_and(|t| t.contains("received")));

    // A scripted robot drives: its marker moves on the plan.
    let _robot = Proc(
        Command::new(env!("CARGO_BIN_EXE_storey"))
            .args(["center", "demo-robot", "--url", &url, "--token", &token, "--drive", "3"])
            .stdout(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let first = d.until(10.0, |d| d.attr("#plan g.robot circle", "cx")).expect("the robot appears on the plan");
    let moved = d.until(10.0, |d| d.attr("#plan g.robot circle", "cx").filter(|x| *x != first));
    assert!(moved.is_some(), "the robot's marker stayed at cx={first}");

    // The recipient's notice: open the link, press "I'm at the door".
    let end = Instant::now() + Duration::from_secs(20);
    let mut link = None;
    while link.is_none() && Instant::now() < end {
        if let Ok(l) = lines.recv_timeout(Duration::from_millis(200))
            && let Some(n) = l.strip_prefix("notice: ")
        {
            let v: Value = serde_json::from_str(n).unwrap();
            link = v["link"].as_str().map(str::to_string);
        }
    }
    let link = link.expect("a notice with a link");
    d.goto(&link);
    assert!(d.until(5.0, |d| d.text("h1")).is_some_and(|t| t.contains("P1")));
    assert!(d.click("#here"));
    assert!(d.until(5.0, |d| d.text("#ok")).is_some_and(|t| t.contains("opens its box")));

    // The dashboard shows it delivered; the link is refused the second time.
    d.goto(&dash);
    let delivered = d.until(15.0, |d| d.attr("#parcels tbody tr[data-id=P1]", "class").filter(|c| c == "delivered"));
    assert_eq!(delivered.as_deref(), Some("delivered"));
    d.goto(&link);
    assert!(d.until(5.0, |d| d.text("#done")).is_some_and(|t| t.contains("used")));
    let again = ureq::Agent::config_builder().http_status_as_error(false).build();
    let again: ureq::Agent = again.into();
    assert_eq!(again.post(&format!("{link}/here")).send("").unwrap().status().as_u16(), 403);

    // A screenshot of the dashboard, as a test artifact.
    d.goto(&dash);
    d.until(5.0, |d| d.text("#status").filter(|t| t == "live"));
    let png = d.call("GET", "/screenshot", None);
    let bytes = storey_elevator::b64::decode(png.as_str().expect("a screenshot")).expect("base64");
    assert!(bytes.starts_with(b"\x89PNG"), "not a PNG");
    let out = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("dashboard.png");
    std::fs::write(&out, &bytes).unwrap();
    eprintln!("dashboard screenshot: {}", out.display());
}
