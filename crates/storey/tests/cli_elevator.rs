//! `storey elevator serve` as a child process on an ephemeral loopback port, ridden by
//! `storey elevator call`: the printed events follow the ride's order, and bad input is a
//! clear message with exit 1.

mod common;
use common::storey;
use std::process::Command;

/// Starts a bank 20x faster than real time; returns it and its URL.
fn bank(extra: &[&str]) -> (common::Served, String) {
    let (bank, url, _) = bank_text(extra);
    (bank, url)
}

/// The same, with the start-up text up to its `ride:` line.
fn bank_text(extra: &[&str]) -> (common::Served, String, String) {
    common::serve(&[&["--speed", "20"], extra].concat())
}

/// A building with two banks: the start-up text names each group (its bank, cars and
/// token scope), and `call --group` rides the bank asked for. With group 1's only car
/// out of service, a call in group 1 is cancelled at once while group 2 serves its own.
#[test]
fn each_bank_is_listed_and_ridden_by_its_group() {
    let (_bank, url, text) = bank_text(&["--building", common::TWO_BANKS, "--fault", "out-of-service:1"]);
    assert!(text.contains("group 1: bank L (cars L1), scope callgiving/group:storey:1\n"), "{text}");
    assert!(text.contains("group 2: bank M (cars M1), scope callgiving/group:storey:2\n"), "{text}");
    assert!(text.contains("--from 1 --to 3 [--group GROUP]"), "{text}");
    let call = |group: &str| {
        let args = ["elevator", "call", "--url", &url, "--client-secret", "s3", "--from", "1", "--to", "3"];
        storey(&[&args[..], &["--group", group, "--json", "--timeout", "60"]].concat())
    };
    let o = call("2");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["served"], true);
    let o = call("1");
    assert_eq!(o.status.code(), Some(1));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["reason"], "cancelled: no_lifts_available", "{j}");
    // A group the site does not have: its scope is not granted (the token endpoint grants
    // only the site's own groups), so the call never starts.
    let o = call("7");
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("cannot grant callgiving/group:storey:7") && err.contains("not scopes of this site"), "{err}");
}

#[test]
fn serve_and_call_ride_from_3_to_7() {
    let (_bank, url) = bank(&[]);
    let o = storey(&["elevator", "call", "--url", &url, "--client-secret", "s3", "--from", "3", "--to", "7", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["served"], true);
    let states: Vec<&str> = j["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["topic"].as_str().unwrap().starts_with("call_state/"))
        .map(|e| e["state"].as_str().unwrap())
        .collect();
    assert_eq!(states, ["being_allocated", "fixed", "being_served", "served_soon", "served"]);
    // Times rise and the ride (from floor 1 to 3, boarding, 3 to 7) takes what the cars'
    // kinematics say: about 29.5 s (see the elevator crate's timing tests), within 1 s.
    let t: Vec<f64> = j["events"].as_array().unwrap().iter().map(|e| e["t_s"].as_f64().unwrap()).collect();
    assert!(t.windows(2).all(|w| w[1] >= w[0]), "{t:?}");
    assert!((t.last().unwrap() - 29.5).abs() < 1.0, "{t:?}");

    // Bad input: an unknown floor, a wrong secret, a bad hold, a server that is not there.
    let cases: [(&[&str], &str); 4] = [
        (&["--client-secret", "s3", "--from", "3", "--to", "42"], "no floor named `42`"),
        (&["--client-secret", "nope", "--from", "3", "--to", "7"], "token refused: HTTP 401"),
        (&["--client-secret", "s3", "--from", "3", "--to", "7", "--hold", "99"], "--hold 99"),
        (&["--url", "http://127.0.0.1:1", "--client-secret", "s3", "--from", "3", "--to", "7"], "Connection refused"),
    ];
    for (args, needle) in cases {
        let mut all = vec!["elevator", "call"];
        if args[0] != "--url" {
            all.extend(["--url", &url]);
        }
        all.extend_from_slice(args);
        let o = storey(&all);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: `{err}` lacks `{needle}`");
    }
}

#[test]
fn an_injected_cancel_fails_the_call_with_its_reason() {
    let (_bank, url) = bank(&["--fault", "cancel"]);
    let o = storey(&["elevator", "call", "--url", &url, "--client-secret", "s3", "--from", "2", "--to", "5"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("cancelled: no_lifts_available"), "{err}");
    let bad = storey(&["elevator", "serve", "--listen", "127.0.0.1:0", "--fault", "door-held:9:5"]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("lift 9 does not exist"));
}

/// `scripts/kone_style_client.mjs` (Node, the `ws` package) talks to the bank the way
/// KONE's published examples do; it must ride unchanged. Needs `node` and a folder with
/// `ws` installed (`STOREY_NODE_DIR`, as `.ci/run` makes); without them the test says so
/// and passes, unless `STOREY_REQUIRE_NODE=1` (CI).
#[test]
fn a_client_written_like_kones_examples_rides_unchanged() {
    kone_style_client(&[]);
}

/// The same client subscribing again on every frame that names its call, as KONE's own
/// example client does: served, each state heard once (the server once answered every
/// subscription with the states so far, and the two looped: the call never advanced).
#[test]
fn a_kone_style_client_subscribing_on_every_event_is_served() {
    kone_style_client(&[("RESUBSCRIBE", "every-event")]);
}

fn kone_style_client(env: &[(&str, &str)]) {
    let dir =
        std::env::var("STOREY_NODE_DIR").ok().filter(|d| std::path::Path::new(d).join("node_modules/ws").is_dir());
    let node = Command::new("node").arg("--version").output().is_ok_and(|o| o.status.success());
    let Some(dir) = dir.filter(|_| node) else {
        assert!(
            std::env::var("STOREY_REQUIRE_NODE").is_err(),
            "STOREY_REQUIRE_NODE=1 but node or STOREY_NODE_DIR/node_modules/ws is missing"
        );
        eprintln!("skipped: node and STOREY_NODE_DIR with `ws` installed are needed");
        return;
    };
    let (_bank, url) = bank(&[]);
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scripts/kone_style_client.mjs");
    let o = Command::new("node")
        .arg(script)
        .env("STOREY_NODE_DIR", &dir)
        .env("API_HOSTNAME", url.trim_start_matches("http://"))
        .env("CLIENT_ID", "storey")
        .env("CLIENT_SECRET", "s3")
        .env("BUILDING_ID", "storey")
        .envs(env.iter().copied())
        .output()
        .expect("node runs");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}\n{}", String::from_utf8_lossy(&o.stderr));
    let states: Vec<String> = out
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| v["subtopic"].as_str().map(|s| s.rsplit('/').next().unwrap().to_string()))
        .collect();
    assert_eq!(states, ["being_allocated", "being_served", "served_soon", "served"], "{out}");
}
