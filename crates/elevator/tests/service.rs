//! The protocol service over the simulator's cars, frames in and out without sockets: the
//! event order and times of a ride are checked against the car's own kinematics.

use serde_json::{Value, json};
use storey_elevator::protocol::{Incoming, read_incoming};
use storey_elevator::{Fault, Out, Service, SiteOptions};
use storey_sim::{BuildingSpec, Sim};

const SCOPE: &str = "callgiving/group:storey:1";

fn quiet_b() -> Sim {
    let mut spec = BuildingSpec::builtin("B").expect("built-in");
    spec.people.per_floor = 0;
    Sim::new(spec)
}

/// Frames sent to `conn`, parsed.
fn frames(svc: &mut Service<Sim>, conn: u64) -> Vec<Incoming> {
    svc.take()
        .into_iter()
        .filter_map(|o| match o {
            Out::Frame { conn: c, text } if c == conn => read_incoming(&text),
            _ => None,
        })
        .collect()
}

fn action(rid: u64, from: u64, to: u64) -> String {
    json!({"type":"lift-call-api-v2","buildingId":"building:storey","groupId":"1","callType":"action",
        "payload":{"request_id":rid,"area":from,"time":"2026-12-17T00:00:00Z","terminal":1,
        "call":{"action":2,"destination":to}}})
    .to_string()
}

fn monitor(rid: &str, topics: &[&str]) -> String {
    json!({"type":"site-monitoring","requestId":rid,"buildingId":"building:storey","groupId":"1",
        "callType":"monitor","payload":{"sub":"t","duration":300,"subtopics":topics}})
    .to_string()
}

/// Runs the bank until `stop` says so (at most `limit_s`), collecting (t, topic, data).
fn run(
    svc: &mut Service<Sim>,
    conn: u64,
    limit_s: f64,
    mut on: impl FnMut(&mut Service<Sim>, f64, &str, &Value) -> bool,
) -> Vec<(f64, String, Value)> {
    let mut log = Vec::new();
    let mut t = 0.0;
    while t < limit_s {
        svc.advance(0.05);
        t = storey_elevator::Bank::now(svc.bank());
        for f in frames(svc, conn) {
            if let Incoming::Event { subtopic, data } = f {
                let done = on(svc, t, &subtopic, &data);
                log.push((t, subtopic, data));
                if done {
                    return log;
                }
            }
        }
    }
    log
}

#[test]
fn a_call_from_3_to_7_is_fixed_served_and_timed_like_the_car() {
    let mut svc = Service::new(quiet_b(), SiteOptions::default(), 0.0);
    let conn = svc.open(vec![SCOPE.into()]);
    svc.handle(conn, &monitor("m", &["lift_+/doors", "lift_+/position", "lift_+/stopping", "call_state/+/+"]));
    let _ = frames(&mut svc, conn);
    svc.handle(conn, &action(41, 3000, 7000));
    let replies = frames(&mut svc, conn);
    let sid = replies
        .iter()
        .find_map(|f| match f {
            Incoming::Result { call_type, data, .. } if call_type == "action" => data["session_id"].as_u64(),
            _ => None,
        })
        .expect("an action result with a session_id");
    let mut boarded_hold = false;
    let mut log: Vec<(f64, String, Value)> = replies
        .into_iter()
        .filter_map(|f| match f {
            Incoming::Event { subtopic, data } => Some((0.0, subtopic, data)),
            _ => None,
        })
        .collect();
    log.extend(run(&mut svc, conn, 300.0, |svc, _, topic, data| {
        // The passenger boards: hold the door 2 s once it is open at 3 (as the robot does).
        if topic.ends_with("/doors") && data["state"] == "OPENED" && data["landing"] == 3000 && !boarded_hold {
            boarded_hold = true;
            let f = json!({"type":"lift-call-api-v2","buildingId":"building:storey","groupId":"1","callType":"hold_open",
                "payload":{"request_id":99,"time":"2026-12-17T00:00:00Z","lift_deck":data["area"],"served_area":3000,
                "hard_time":2,"soft_time":0}});
            svc.handle(conn, &f.to_string());
        }
        topic.starts_with(&format!("call_state/{sid}/served")) && !topic.ends_with("served_soon")
    }));
    let states: Vec<&str> = log
        .iter()
        .filter(|(_, t, _)| t.starts_with("call_state/"))
        .map(|(_, t, _)| t.rsplit('/').next().unwrap())
        .collect();
    assert_eq!(states, ["being_allocated", "fixed", "being_served", "served_soon", "served"], "{log:#?}");
    let at = |state: &str| log.iter().find(|(_, t, _)| t.ends_with(&format!("/{state}"))).unwrap().0;
    // Car A1 starts at floor 1 (index 0, z 0), A2 at floor 8: both are 2 floors or more away;
    // the nearer goes. Building B: 3.5 m floors (spec), 1.5 m/s, 0.8 m/s², door 2 s open.
    let b = BuildingSpec::builtin("B").unwrap();
    let z = |name: &str| b.floors[b.floor_index(name).unwrap()].elevation_m;
    let trip = |d: f64| {
        let (v, a) = (1.5f64, 0.8f64);
        if d < v * v / a { 2.0 * (d / a).sqrt() } else { d / v + v / a }
    };
    let to_3 = trip(z("3") - z("1")) + 2.0;
    assert!(
        (at("being_served") - to_3).abs() < 0.3,
        "doors open at 3 after {} s, kinematics say {to_3}",
        at("being_served")
    );
    // Doors: open 2 s + dwell 4 s (the 2 s hold inside it) + close 2.5 s, then the trip 3→7.
    let ride = trip(z("7") - z("3"));
    let expect_served = to_3 + 4.0 + 2.5 + ride + 2.0;
    assert!((at("served") - expect_served).abs() < 0.5, "served at {} s, kinematics say {expect_served}", at("served"));
    // The doors at 3 open before the car moves on, and it stands at 7 before they open there.
    let door_events: Vec<(f64, i64, String)> = log
        .iter()
        .filter(|(_, t, _)| t.ends_with("/doors"))
        .map(|(t, _, d)| (*t, d["landing"].as_i64().unwrap(), d["state"].as_str().unwrap().to_string()))
        .collect();
    let seq: Vec<String> = door_events.iter().map(|(_, l, s)| format!("{l}:{s}")).collect();
    assert_eq!(
        seq,
        ["3000:OPENING", "3000:OPENED", "3000:CLOSING", "3000:CLOSED", "7000:OPENING", "7000:OPENED"],
        "{door_events:?}"
    );
    let stopping: Vec<&Value> = log.iter().filter(|(_, t, _)| t.ends_with("/stopping")).map(|(_, _, d)| d).collect();
    assert!(stopping.iter().any(|d| d["decks"]["doors"][0]["inbound"][0] == sid), "{stopping:?}");
    assert!(stopping.iter().any(|d| d["decks"]["doors"][0]["outbound"][0] == sid), "{stopping:?}");
}

#[test]
fn faults_surface_as_call_states_and_lift_events() {
    // A call cancelled with no_lifts_available.
    let mut svc = Service::new(quiet_b(), SiteOptions::default(), 0.0);
    let conn = svc.open(vec![SCOPE.into()]);
    svc.handle(conn, &monitor("m", &["call_state/+/+", "lift_+/status", "lift_+/doors"]));
    svc.inject(Fault::CancelNextCall);
    svc.handle(conn, &action(1, 3000, 7000));
    let log = run(&mut svc, conn, 5.0, |_, _, t, _| t.ends_with("/cancelled"));
    let last = &log.last().unwrap().2;
    assert_eq!(last["cancel_reason"], "no_lifts_available");
    // Both cars out of service: the next call finds no lift; the status events say why.
    svc.inject(Fault::OutOfService { lift: 0 });
    svc.inject(Fault::OutOfService { lift: 1 });
    svc.handle(conn, &action(2, 3000, 7000));
    let log = run(&mut svc, conn, 5.0, |_, _, t, _| t.ends_with("/cancelled"));
    let status: Vec<&Value> = log.iter().filter(|(_, t, _)| t.ends_with("/status")).map(|(_, _, d)| d).collect();
    assert_eq!(status.len(), 2, "{log:?}");
    assert!(status.iter().all(|d| d["fault_active"] == true && d["lift_mode"] == -1));
    assert_eq!(log.last().unwrap().2["cancel_reason"], "no_lifts_available");
    // Back in service; a skipped floor cancels the call with stop_skipped.
    svc.inject(Fault::BackInService { lift: 0 });
    svc.inject(Fault::BackInService { lift: 1 });
    svc.handle(conn, &action(3, 3000, 7000));
    let mut skipped = false;
    let log = run(&mut svc, conn, 120.0, |svc, _, t, _| {
        if t.ends_with("/fixed") && !skipped {
            skipped = true;
            svc.inject(Fault::SkipFloor { lift: 0 });
            svc.inject(Fault::SkipFloor { lift: 1 });
        }
        t.ends_with("/cancelled") || t.ends_with("/being_served")
    });
    assert_eq!(log.last().unwrap().2["cancel_reason"], "stop_skipped", "{log:?}");
    // A person holding the door: it stays open past the dwell, and nudging is announced.
    svc.handle(conn, &action(4, 3000, 7000));
    let mut opened = None;
    let log = run(&mut svc, conn, 120.0, |svc, t, topic, d| {
        if topic.ends_with("/doors") && d["state"] == "OPENED" && d["landing"] == 3000 && opened.is_none() {
            opened = Some(t);
            let lift = if topic.starts_with("lift_1") { 0 } else { 1 };
            svc.inject(Fault::DoorHeld { lift, seconds: 15.0 });
        }
        topic.ends_with("/doors") && d["state"] == "CLOSING"
    });
    let opened = opened.expect("doors opened at 3");
    let closing = log.last().unwrap().0;
    assert!(log.iter().any(|(_, _, d)| d["state"] == "NUDGING"), "{log:?}");
    assert!(closing - opened > 14.9, "held {} s", closing - opened);
}

#[test]
fn bad_requests_get_a_reason_and_the_service_goes_on() {
    let mut svc = Service::new(quiet_b(), SiteOptions::default(), 0.0);
    let conn = svc.open(vec![SCOPE.into()]);
    let weak = svc.open(vec!["application/inventory".into()]);
    let cases: Vec<(u64, String, u16, &str)> = vec![
        (conn, "{not json".into(), 400, "malformed JSON"),
        (conn, r#"{"type":"fly"}"#.into(), 400, "unknown type"),
        (conn, action(5, 3000, 7000).replace("\"action\",", "\"warp\","), 400, "unknown callType"),
        (conn, action(6, 3000, 7000).replace("\"terminal\":1,", ""), 400, "payload.terminal"),
        (conn, action(7, 3500, 7000), 400, "unknown area 3500"),
        (conn, action(8, 3000, 70000), 400, "unknown area 70000"),
        (conn, action(9, 3000, 7000).replace("building:storey", "building:elsewhere"), 404, "unknown buildingId"),
        (conn, action(10, 3000, 7000).replace("\"groupId\":\"1\"", "\"groupId\":\"9\""), 404, "unknown groupId"),
        (weak, action(11, 3000, 7000), 403, "scopes"),
        (conn, action(12, 3000, 3000), 400, "equals"),
        (conn, monitor("x", &["lift_+/doors"]).replace("\"duration\":300", "\"duration\":301"), 400, "duration"),
    ];
    for (c, frame, status, needle) in cases {
        svc.handle(c, &frame);
        let got = frames(&mut svc, c);
        match got.as_slice() {
            [Incoming::Reply { status: s, message: Some(m), .. }] => {
                assert_eq!(*s, status, "{frame}: {m}");
                assert!(m.contains(needle), "{frame}: `{m}` lacks `{needle}`");
            }
            other => panic!("{frame}: {other:?}"),
        }
    }
    // A duplicate request id on one connection: 409. The service still serves calls.
    svc.handle(conn, &action(20, 3000, 7000));
    assert!(frames(&mut svc, conn).iter().any(|f| matches!(f, Incoming::Reply { status: 201, .. })));
    svc.handle(conn, &action(20, 3000, 7000));
    assert!(frames(&mut svc, conn).iter().any(|f| matches!(f, Incoming::Reply { status: 409, .. })));
    assert_eq!(svc.active_calls(), 1);
}

#[test]
fn dispatch_sends_the_car_that_comes_first_but_never_a_full_one() {
    let call_deck = |svc: &mut Service<Sim>, conn: u64, rid: u64, size: u32| -> Value {
        let f = action(rid, 3000, 7000).replace("\"action\":2,", &format!("\"action\":2,\"group_size\":{size},"));
        svc.handle(conn, &f);
        let _ = frames(svc, conn);
        let log = run(svc, conn, 2.0, |_, _, t, _| t.ends_with("/fixed") || t.ends_with("/cancelled"));
        log.last().map(|l| l.2.clone()).unwrap_or(Value::Null)
    };
    let topics = ["call_state/+/+"];
    // Empty cars: A1 (floor 1) is nearer floor 3 than A2 (floor 8): A1's deck.
    let mut svc = Service::new(quiet_b(), SiteOptions::default(), 0.0);
    let conn = svc.open(vec![SCOPE.into()]);
    svc.handle(conn, &monitor("m", &topics));
    assert_eq!(call_deck(&mut svc, conn, 1, 1)["allocated_lift_deck"][0], 1_001_010);
    // A1 carrying its capacity (13 by default): A2 comes instead, though later.
    let mut sim = quiet_b();
    for _ in 0..13 {
        let i = sim.add_person(0, [5.4, 5.9]);
        sim.people[i].activity = storey_sim::Activity::Riding { car: 0, to: 1 };
    }
    let mut svc = Service::new(sim, SiteOptions::default(), 0.0);
    let conn = svc.open(vec![SCOPE.into()]);
    svc.handle(conn, &monitor("m", &topics));
    let fixed = call_deck(&mut svc, conn, 2, 1);
    assert_eq!(fixed["allocated_lift_deck"][0], 1_002_010, "{fixed}");
    // A group larger than any car: no lift.
    let none = call_deck(&mut svc, conn, 3, 14);
    assert_eq!(none["cancel_reason"], "no_lifts_available", "{none}");
}

#[test]
fn a_call_resent_on_a_resumed_session_is_answered_from_the_first_reply_not_called_twice() {
    let mut svc = Service::new(quiet_b(), SiteOptions::default(), 0.0);
    let a = svc.open(vec![SCOPE.into()]);
    svc.handle(a, r#"{"type":"create-session","requestId":"s"}"#);
    let sid = frames(&mut svc, a)
        .into_iter()
        .find_map(|f| match f {
            Incoming::Reply { data, .. } => data["sessionId"].as_str().map(str::to_string),
            _ => None,
        })
        .unwrap();
    svc.handle(a, &action(77, 3000, 7000));
    let first = frames(&mut svc, a);
    svc.inject(Fault::DropConnections);
    let b = svc.open(vec![SCOPE.into()]);
    svc.handle(b, &format!(r#"{{"type":"resume-session","requestId":"r","sessionId":"{sid}"}}"#));
    svc.handle(b, &action(77, 3000, 7000));
    let again = frames(&mut svc, b);
    let result = |fs: &[Incoming]| {
        fs.iter()
            .find_map(|f| match f {
                Incoming::Result { call_type, data, .. } if call_type == "action" => Some(data.clone()),
                _ => None,
            })
            .unwrap()
    };
    assert_eq!(result(&first), result(&again));
    assert_eq!(svc.active_calls(), 1);
    // Without the session (a fresh connection), the same id is a new call.
    let c = svc.open(vec![SCOPE.into()]);
    svc.handle(c, &action(77, 3000, 7000));
    let _ = frames(&mut svc, c);
    assert_eq!(svc.active_calls(), 2);
}

/// A client that subscribes after its call (as KONE's examples do) learns the states it
/// missed, in order — also when the car was fixed before its subscription arrived (the
/// race the Node client of `cli_elevator.rs` met when allocation took under 100 ms).
#[test]
fn a_late_subscriber_learns_every_call_state_so_far() {
    let mut svc = Service::new(quiet_b(), SiteOptions::default(), 0.0);
    let conn = svc.open(vec![SCOPE.into()]);
    // Only `fixed` is watched at first: it marks the moment the others were missed.
    svc.handle(conn, &monitor("fixed", &["call_state/+/fixed"]));
    let _ = frames(&mut svc, conn);
    svc.handle(conn, &action(7, 3000, 7000));
    let sid = frames(&mut svc, conn)
        .iter()
        .find_map(|f| match f {
            Incoming::Result { call_type, data, .. } if call_type == "action" => data["session_id"].as_u64(),
            _ => None,
        })
        .expect("an action result with a session_id");
    // Until the call has a car.
    let log = run(&mut svc, conn, 10.0, |_, _, topic, _| topic == format!("call_state/{sid}/fixed"));
    assert!(log.iter().any(|(_, t, _)| t.ends_with("/fixed")), "the call got no car within 10 s: {log:#?}");
    let topics: Vec<String> = ["being_allocated", "being_served", "served_soon", "served"]
        .iter()
        .map(|s| format!("call_state/{sid}/{s}"))
        .collect();
    let refs: Vec<&str> = topics.iter().map(String::as_str).collect();
    svc.handle(conn, &monitor("late", &refs));
    let states: Vec<String> = frames(&mut svc, conn)
        .into_iter()
        .filter_map(|f| match f {
            Incoming::Event { subtopic, .. } => Some(subtopic.rsplit('/').next().unwrap().to_string()),
            _ => None,
        })
        .collect();
    assert_eq!(states, ["being_allocated"]);
}

/// Two banks (groups) name their lifts by the same ids (`lift_1` in each): a subscription
/// hears its own group's lifts and calls, never the other's.
#[test]
fn a_subscription_hears_its_own_group_only() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../sim/buildings/two-banks.toml");
    let mut spec = BuildingSpec::load(std::path::Path::new(path)).expect("the two-bank building");
    spec.people.per_floor = 0;
    let mut svc = Service::new(Sim::new(spec), SiteOptions::default(), 0.0);
    let scopes = vec!["callgiving/group:storey:1".into(), "callgiving/group:storey:2".into()];
    let (one, two) = (svc.open(scopes.clone()), svc.open(scopes));
    let sub = |g: &str| {
        json!({"type":"site-monitoring","requestId":"m","buildingId":"building:storey","groupId":g,
            "callType":"monitor","payload":{"sub":"t","duration":300,"subtopics":["lift_+/status","lift_+/doors","call_state/+/+"]}})
        .to_string()
    };
    svc.handle(one, &sub("1"));
    svc.handle(two, &sub("2"));
    // Deck areas say whose lift an event is: group g's lift n has 1 000 000 g + 1000 n + 10.
    let decks = |frames: &[Incoming]| -> Vec<u64> {
        let mut d: Vec<u64> = frames
            .iter()
            .filter_map(|f| match f {
                Incoming::Event { subtopic, data } if subtopic.ends_with("/status") => {
                    data["decks"][0]["area"].as_u64()
                }
                Incoming::Event { data, .. } => data["area"].as_u64(),
                _ => None,
            })
            .collect();
        d.dedup();
        d
    };
    let out = svc.take();
    let of = |conn: u64| -> Vec<Incoming> {
        out.iter()
            .filter_map(|o| match o {
                Out::Frame { conn: c, text } if *c == conn => read_incoming(text),
                _ => None,
            })
            .collect()
    };
    assert_eq!((decks(&of(one)), decks(&of(two))), (vec![1_001_010], vec![2_001_010]), "the lifts' present state");
    // L1 (group 1) goes out of service and a call is made in group 1: group 2 hears nothing.
    svc.inject(Fault::OutOfService { lift: 0 });
    svc.inject(Fault::BackInService { lift: 0 });
    svc.handle(one, &action(7, 1000, 3000));
    let (mut log_one, mut heard) = (Vec::new(), Vec::new());
    let served = |log: &[(String, Value)]| log.iter().any(|(t, _)| t.ends_with("/being_served"));
    while !served(&log_one) && storey_elevator::Bank::now(svc.bank()) < 60.0 {
        for o in svc.take() {
            if let Out::Frame { conn, text } = o
                && let Some(Incoming::Event { subtopic, data }) = read_incoming(&text)
            {
                if conn == one { log_one.push((subtopic, data)) } else { heard.push((subtopic, data)) }
            }
        }
        svc.advance(0.05);
    }
    assert!(served(&log_one), "{log_one:?}");
    assert!(log_one.iter().any(|(t, d)| t == "lift_1/status" && d["lift_mode"] == -1), "{log_one:?}");
    assert!(log_one.iter().any(|(t, _)| t.ends_with("/fixed")), "{log_one:?}");
    assert!(heard.is_empty(), "group 2 heard group 1: {heard:?}");
}

/// A connection remembers at most `max_request_ids` request ids for its duplicate check
/// (900 pings with 60 kB ids grew the server by 104 MB before), and refuses an id longer
/// than `max_request_id_bytes`.
#[test]
fn request_ids_kept_per_connection_are_bounded_and_long_ones_refused() {
    let options = SiteOptions { max_request_ids: 16, ..SiteOptions::default() };
    let mut svc = Service::new(quiet_b(), options, 0.0);
    let conn = svc.open(vec![SCOPE.into()]);
    let ping = |rid: &str| {
        json!({"type":"common-api","requestId":rid,"buildingId":"building:storey","groupId":"1","callType":"ping"})
            .to_string()
    };
    let statuses = |svc: &mut Service<Sim>| -> Vec<u16> {
        frames(svc, conn)
            .into_iter()
            .filter_map(|f| match f {
                Incoming::Reply { status, .. } => Some(status),
                _ => None,
            })
            .collect()
    };
    svc.handle(conn, &ping("first"));
    svc.handle(conn, &ping("first"));
    assert_eq!(statuses(&mut svc), [201, 409], "a duplicate within the window");
    for i in 0..16 {
        svc.handle(conn, &ping(&format!("other-{i}")));
    }
    let _ = frames(&mut svc, conn);
    // 16 newer ids later, `first` is forgotten: a new request again.
    svc.handle(conn, &ping("first"));
    assert_eq!(statuses(&mut svc), [201]);
    svc.handle(conn, &ping(&"x".repeat(129)));
    assert_eq!(statuses(&mut svc), [400]);
}
