//! The simulated bank served on loopback (ephemeral ports) and ridden by the client: a
//! ride's events against the car's kinematics, two clients at once, a resumed session,
//! every injected fault as its typed event, and bad input that gets a reason while the
//! server goes on serving the others.

use futures_util::SinkExt;
use std::time::{Duration, Instant};
use storey_elevator::client::{ClientOptions, Event, LiftEvent, Link, Request};
use storey_elevator::ride::{RideOptions, RideReport, ride};
use storey_elevator::server::{Server, ServerOptions};
use storey_elevator::{Fault, SiteOptions};
use storey_sim::{BuildingSpec, Sim};
use tokio_tungstenite::tungstenite::Message;

mod common;
use common::*;

/// Waits for an event matching `f` (at most `secs` real seconds), keeping the others.
fn wait_for(link: &Link, secs: f64, seen: &mut Vec<Event>, f: impl Fn(&Event) -> bool) -> Option<Event> {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    while Instant::now() < end {
        if let Some(e) = link.wait(Duration::from_millis(50)) {
            if f(&e) {
                return Some(e);
            }
            seen.push(e);
        }
    }
    None
}

fn states(r: &RideReport) -> Vec<&str> {
    r.events.iter().filter(|e| e.topic.starts_with("call_state/")).map(|e| e.state.as_str()).collect()
}

fn trip(d: f64) -> f64 {
    // Building B's cars: 1.5 m/s, 0.8 m/s² (trapezoid; a triangle when short).
    let (v, a) = (1.5f64, 0.8f64);
    if d < v * v / a { 2.0 * (d / a).sqrt() } else { d / v + v / a }
}

#[test]
fn the_client_rides_from_3_to_7_in_order_and_in_time() {
    let rt = runtime();
    let server = serve(&rt, SiteOptions::default());
    let link = link(&server);
    let report = ride(&link, "3", "7", &RideOptions { hold_s: 3.0, timeout_s: 60.0 }, |_| {}).expect("ride");
    assert!(report.served, "{report:#?}");
    assert_eq!(states(&report), ["being_allocated", "fixed", "being_served", "served_soon", "served"], "{report:#?}");
    let doors: Vec<&str> =
        report.events.iter().filter(|e| e.topic.ends_with("/doors")).map(|e| e.state.as_str()).collect();
    assert_eq!(
        doors,
        ["OPENING at 3000", "OPENED at 3000", "CLOSING at 3000", "CLOSED at 3000", "OPENING at 7000", "OPENED at 7000"],
        "{report:#?}"
    );
    // Positions: the car stands at 3 before the doors there open and moves between.
    let i_open3 = report.events.iter().position(|e| e.state == "OPENED at 3000").unwrap();
    let i_move = report.events.iter().position(|e| e.topic.ends_with("/position") && !e.state.starts_with("STANDING"));
    assert!(i_move.is_some_and(|m| m != i_open3), "{report:#?}");
    // Times against the car's kinematics (3.5 m floors; the first car is 2 floors below).
    let spec = BuildingSpec::builtin("B").unwrap();
    let z = |n: &str| spec.floors[spec.floor_index(n).unwrap()].elevation_m;
    let t = |state: &str| report.events.iter().find(|e| e.state == state).unwrap().t_s;
    let to_3 = trip(z("3") - z("1")) + 2.0;
    // The ticker samples the bank every 0.2 bank seconds.
    assert!((t("being_served") - to_3).abs() < 0.5, "being_served at {} s, kinematics {to_3}", t("being_served"));
    let served = to_3 + 4.0 + 2.5 + trip(z("7") - z("3")) + 2.0;
    assert!((t("served") - served).abs() < 0.8, "served at {} s, kinematics {served}", t("served"));
    link.close();
    rt.block_on(server.shutdown());
}

#[test]
fn two_clients_at_once_get_distinct_sessions_and_both_are_served() {
    let rt = runtime();
    let server = serve(&rt, SiteOptions::default());
    let (a, b) = (link(&server), link(&server));
    let ra = std::thread::spawn(move || ride(&a, "2", "6", &RideOptions { hold_s: 2.0, timeout_s: 60.0 }, |_| {}));
    let rb = std::thread::spawn(move || ride(&b, "5", "1", &RideOptions { hold_s: 2.0, timeout_s: 60.0 }, |_| {}));
    let (ra, rb) = (ra.join().unwrap().expect("ride a"), rb.join().unwrap().expect("ride b"));
    assert!(ra.served && rb.served, "{ra:#?} {rb:#?}");
    assert_ne!(ra.session_id, rb.session_id);
    rt.block_on(server.shutdown());
}

#[test]
fn a_dropped_connection_is_resumed_and_keeps_its_call() {
    let rt = runtime();
    let server = serve(&rt, SiteOptions::default());
    let link = link(&server);
    let mut dropped = false;
    let report = ride(&link, "3", "7", &RideOptions { hold_s: 2.0, timeout_s: 60.0 }, |e| {
        if e.state == "fixed" && !dropped {
            dropped = true;
            server.inject(Fault::DropConnections);
        }
    })
    .expect("ride");
    assert!(dropped);
    let topics: Vec<&str> = report.events.iter().map(|e| e.topic.as_str()).collect();
    let drop_at = topics.iter().position(|t| *t == "link/disconnected").expect("the drop is reported");
    assert!(report.events.iter().any(|e| e.topic == "link/connected" && e.state == "resumed=true"), "{report:#?}");
    assert!(report.served, "{report:#?}");
    assert!(topics[drop_at..].iter().any(|t| t.starts_with("call_state/")), "{report:#?}");
    // A token that expires mid-ride: a new token, the session resumed, the call served.
    let mut expired = false;
    let report = ride(&link, "6", "2", &RideOptions { hold_s: 2.0, timeout_s: 60.0 }, |e| {
        if e.state == "being_served" && !expired {
            expired = true;
            server.inject(Fault::ExpireTokens);
        }
    })
    .expect("ride");
    assert!(report.events.iter().any(|e| e.topic == "link/token"), "{report:#?}");
    assert!(report.events.iter().any(|e| e.topic == "link/connected" && e.state == "resumed=true"), "{report:#?}");
    assert!(report.served, "{report:#?}");
    rt.block_on(server.shutdown());
}

#[test]
fn every_injected_fault_reaches_the_client_as_its_typed_event() {
    let rt = runtime();
    let server = serve(&rt, SiteOptions::default());
    let link = link(&server);
    let mut seen = Vec::new();
    assert!(wait_for(&link, 5.0, &mut seen, |e| matches!(e, Event::Connected { resumed: false, .. })).is_some());
    let topics = ["lift_+/doors", "lift_+/status", "call_state/+/+"].map(String::from).to_vec();
    let mon = link.send(Request::Monitor { subtopics: topics, duration_s: storey_elevator::SUBSCRIPTION_S }).unwrap();
    assert!(
        wait_for(&link, 5.0, &mut seen, |e| matches!(e, Event::Reply { request_id, .. } if *request_id == mon))
            .is_some()
    );
    let call = Request::Call { area: 3000, destination: 7000, action: 2, terminal: 1 };

    // A reply never sent: the request times out.
    server.inject(Fault::SwallowNextReply);
    let id = link.send(Request::Ping).unwrap();
    assert!(wait_for(&link, 5.0, &mut seen, |e| *e == Event::Timeout { request_id: id }).is_some(), "{seen:?}");

    // A call cancelled with no_lifts_available.
    server.inject(Fault::CancelNextCall);
    link.send(call.clone()).unwrap();
    let e = wait_for(&link, 5.0, &mut seen, |e| matches!(e, Event::CallState { state, .. } if state == "cancelled"));
    assert!(matches!(&e, Some(Event::CallState { cancel_reason: Some(r), .. }) if r == "no_lifts_available"), "{e:?}");

    // A car out of service.
    server.inject(Fault::OutOfService { lift: 1 });
    let e = wait_for(&link, 5.0, &mut seen, |e| matches!(e, Event::Lift { event: LiftEvent::Status { .. }, .. }));
    assert!(
        matches!(
            e,
            Some(Event::Lift { lift_id: 2, event: LiftEvent::Status { fault_active: true, lift_mode: -1 }, .. })
        ),
        "{e:?}"
    );

    // A door held open by a person: nudging.
    link.send(call.clone()).unwrap();
    let e = wait_for(
        &link,
        10.0,
        &mut seen,
        |e| matches!(e, Event::Lift { event: LiftEvent::Doors { landing: 3000, state }, .. } if state == "OPENED"),
    );
    assert!(e.is_some(), "{seen:?}");
    server.inject(Fault::DoorHeld { lift: 0, seconds: 10.0 });
    let e = wait_for(
        &link,
        5.0,
        &mut seen,
        |e| matches!(e, Event::Lift { event: LiftEvent::Doors { state, .. }, .. } if state == "NUDGING"),
    );
    assert!(e.is_some(), "{seen:?}");

    // A car that skips the floor: the call is cancelled with stop_skipped.
    let e = wait_for(
        &link,
        10.0,
        &mut seen,
        |e| matches!(e, Event::Lift { event: LiftEvent::Doors { state, .. }, .. } if state == "CLOSED"),
    );
    assert!(e.is_some(), "{seen:?}");
    server.inject(Fault::SkipFloor { lift: 0 });
    let e = wait_for(&link, 10.0, &mut seen, |e| matches!(e, Event::CallState { state, .. } if state == "cancelled"));
    assert!(
        matches!(&e, Some(Event::CallState { cancel_reason: Some(r), .. }) if r == "stop_skipped"),
        "{e:?} {seen:?}"
    );

    // A token that expires mid-ride: reported, a new token, the session resumed.
    server.inject(Fault::ExpireTokens);
    assert!(wait_for(&link, 5.0, &mut seen, |e| *e == Event::TokenExpired).is_some(), "{seen:?}");
    assert!(
        wait_for(&link, 5.0, &mut seen, |e| matches!(e, Event::Connected { resumed: true, .. })).is_some(),
        "{seen:?}"
    );

    // A dropped connection: reported and resumed.
    server.inject(Fault::DropConnections);
    assert!(wait_for(&link, 5.0, &mut seen, |e| matches!(e, Event::Disconnected { .. })).is_some());
    assert!(wait_for(&link, 5.0, &mut seen, |e| matches!(e, Event::Connected { resumed: true, .. })).is_some());
    link.close();
    rt.block_on(server.shutdown());
}

#[test]
fn bad_input_gets_a_status_or_a_close_with_a_reason_and_others_are_still_served() {
    let rt = runtime();
    // The defaults: 64 kB frames, 200 frames per second.
    let server = serve(&rt, SiteOptions::default());
    let url = server.url();
    rt.block_on(async {
        // Credentials and tokens.
        let u = url.clone();
        let (s, body) = tokio::task::spawn_blocking(move || post_token(&u, "robot:wrong", "callgiving/storey")).await.unwrap();
        assert_eq!(s, 401, "{body}");
        let u = url.clone();
        let (s, body) = tokio::task::spawn_blocking(move || post_token(&u, "robot:s3cret", "callgiving/elsewhere")).await.unwrap();
        assert_eq!(s, 400, "{body}");
        assert!(body.contains("invalid_scope"));
        assert_eq!(raw_with(&url, "forged").await.err(), Some(401));
        let stale = token(&url, "callgiving/group:storey:1").await;
        server.inject(Fault::ExpireTokens);
        assert_eq!(raw_with(&url, &stale).await.err(), Some(401));
        assert_eq!(raw_with(&url, "").await.err(), Some(401));

        // A healthy neighbour that must keep being served.
        let mut good = raw(&url, "callgiving/group:storey:1").await.unwrap();
        let ping = r#"{"type":"common-api","requestId":"p1","buildingId":"building:storey","groupId":"1","callType":"ping"}"#;

        // Wrong scope: 403 on a call.
        let mut weak = raw(&url, "application/inventory").await.unwrap();
        let call = r#"{"type":"lift-call-api-v2","buildingId":"building:storey","groupId":"1","callType":"action","payload":{"request_id":1,"area":3000,"time":"2026-12-17T00:00:00Z","terminal":1,"call":{"action":2,"destination":7000}}}"#;
        weak.send(Message::Text(call.into())).await.unwrap();
        let m = next_text(&mut weak).await.unwrap();
        assert!(m.to_text().unwrap().contains("\"statusCode\":403"), "{m:?}");

        // Malformed JSON: 400, the connection stays.
        let mut bad = raw(&url, "callgiving/group:storey:1").await.unwrap();
        bad.send(Message::Text("{\"type\":".into())).await.unwrap();
        let m = next_text(&mut bad).await.unwrap();
        assert!(m.to_text().unwrap().contains("malformed JSON"), "{m:?}");

        // Oversize frame: closed with 1009 and a reason.
        let big = format!(r#"{{"type":"common-api","pad":"{}"}}"#, "x".repeat(70 * 1024));
        bad.send(Message::Text(big.into())).await.unwrap();
        match next_text(&mut bad).await {
            Some(Message::Close(Some(f))) => {
                assert_eq!(u16::from(f.code), 1009);
                assert!(f.reason.contains("exceeds"), "{f:?}");
            }
            other => panic!("expected a close, got {other:?}"),
        }

        // A flood: 1,000 frames as fast as they go; closed with 1008 and a reason.
        let mut flood = raw(&url, "callgiving/group:storey:1").await.unwrap();
        for i in 0..1000 {
            let f = ping.replace("p1", &format!("f{i}"));
            if flood.send(Message::Text(f.into())).await.is_err() {
                break;
            }
        }
        let mut closed = None;
        while let Some(m) = next_text(&mut flood).await {
            if let Message::Close(f) = m {
                closed = f;
                break;
            }
        }
        let f = closed.expect("the flood is closed");
        assert_eq!(u16::from(f.code), 1008);
        assert!(f.reason.contains("frames per second"), "{f:?}");

        // The neighbour is still served.
        good.send(Message::Text(ping.into())).await.unwrap();
        let m = next_text(&mut good).await.unwrap();
        assert!(m.to_text().unwrap().contains("\"statusCode\":201"), "{m:?}");
    });
    rt.block_on(server.shutdown());
}

#[test]
fn an_idle_socket_is_closed_with_a_reason() {
    let rt = runtime();
    let server = serve(&rt, SiteOptions { idle_timeout_s: 0.5, ..SiteOptions::default() });
    let url = server.url();
    rt.block_on(async {
        let mut ws = raw(&url, "callgiving/group:storey:1").await.unwrap();
        match next_text(&mut ws).await {
            Some(Message::Close(Some(f))) => assert!(f.reason.contains("idle"), "{f:?}"),
            other => panic!("expected a close, got {other:?}"),
        }
    });
    rt.block_on(server.shutdown());
}

/// One link rides two banks: each request names its group, subscriptions are kept and
/// renewed per group (the token covers both), and a subscription cut short is not renewed.
/// Group 1's L1 is out of service and group 2's M1 is not, so a `lift_1/status` event says
/// whose lift it is.
#[test]
fn one_link_serves_two_groups_and_drops_a_group_cut_short() {
    use storey_elevator::{CUT_SHORT_S, SUBSCRIPTION_S};
    let rt = runtime();
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../sim/buildings/two-banks.toml");
    let mut spec = BuildingSpec::load(std::path::Path::new(path)).expect("the two-bank building");
    spec.people.per_floor = 0;
    let options = ServerOptions {
        speed: SPEED,
        tick_s: 0.02,
        client_id: "robot".into(),
        client_secret: "s3cret".into(),
        ..ServerOptions::default()
    };
    let server = rt.block_on(Server::start(Sim::new(spec), options, "127.0.0.1:0".parse().unwrap())).expect("server");
    server.inject(Fault::OutOfService { lift: 0 });
    let mut o = ClientOptions::new(&server.url(), "robot", "s3cret");
    o.scopes = vec!["callgiving/group:storey:1".into(), "callgiving/group:storey:2".into()];
    o.resubscribe_every_s = 0.3;
    let link = Link::connect(o).expect("link");
    let mut seen = Vec::new();
    assert!(wait_for(&link, 5.0, &mut seen, |e| matches!(e, Event::Connected { .. })).is_some(), "{seen:?}");
    let status = |e: &Event| match e {
        Event::Lift { lift_id: 1, event: LiftEvent::Status { lift_mode, .. }, .. } => Some(*lift_mode),
        _ => None,
    };
    let topics = vec!["lift_+/status".to_string()];
    let monitor = |duration_s| Request::Monitor { subtopics: topics.clone(), duration_s };
    link.send_in(1, Some("2"), monitor(SUBSCRIPTION_S)).unwrap();
    let e = wait_for(&link, 5.0, &mut seen, |e| status(e).is_some());
    assert_eq!(e.as_ref().and_then(status), Some(0), "group 2's lift 1 is in service: {e:?}");
    link.send_in(2, Some("1"), monitor(SUBSCRIPTION_S)).unwrap();
    let e = wait_for(&link, 5.0, &mut seen, |e| status(e).is_some());
    assert_eq!(e.as_ref().and_then(status), Some(-1), "group 1's lift 1 is out of service: {e:?}");
    // Group 1 cut short; a second of bank time later (0.1 s here) and past several
    // renewals, L1 back in service is not heard, M1 going out of service is.
    link.send_in(3, Some("1"), monitor(CUT_SHORT_S)).unwrap();
    std::thread::sleep(Duration::from_millis(1200));
    let _ = link.poll();
    server.inject(Fault::BackInService { lift: 0 });
    server.inject(Fault::OutOfService { lift: 1 });
    let mut heard = Vec::new();
    let e = wait_for(&link, 5.0, &mut heard, |e| status(e).is_some());
    assert_eq!(e.as_ref().and_then(status), Some(-1), "M1 out of service heard first: {e:?} after {heard:?}");
    // (Each renewal brings M1's present state again; L1 in service would say 0.)
    let more = wait_for(&link, 1.0, &mut heard, |e| status(e) == Some(0));
    assert!(more.is_none(), "L1 heard after its group was cut short: {more:?}");
    link.close();
}
