//! A robot connected in process (`CenterServer::connect_local`) to a center on a manual
//! clock, as a simulated day runs it: the same hello / acknowledgement handling as the
//! WebSocket, the recipient's answer through the real HTTP endpoint on loopback, and the
//! absent timeout and notices only when the owner calls `housekeeping` at its own time.

use std::sync::{Arc, Mutex};
use storey_center::center::{AsGiven, Center, CenterOptions};
use storey_center::link::{CenterMsg, RobotLink, RobotMsg};
use storey_center::server::{CenterServer, Clock, ManualClock, Notifier};
use storey_center::store::SqliteStore;

struct Inbox(Arc<Mutex<Vec<String>>>);

impl Notifier for Inbox {
    fn notify(&self, body: &str) -> Result<(), String> {
        self.0.lock().unwrap().push(body.to_owned());
        Ok(())
    }
}

fn msgs(link: &mut RobotLink, frames: Vec<String>) -> Vec<CenterMsg> {
    frames.iter().filter_map(|f| link.receive(f)).collect()
}

#[test]
fn a_local_robot_on_a_manual_clock_gets_its_tour_answers_and_timeouts_when_due() {
    let dir = tempfile::tempdir().unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
    let store = SqliteStore::open(&dir.path().join("c.sqlite")).unwrap();
    let options = CenterOptions { absent_timeout_s: 30.0, ..CenterOptions::default() };
    let center = Center::new(Box::new(store), options, Box::new(AsGiven)).unwrap();
    let (clock, inbox) = (ManualClock::default(), Arc::new(Mutex::new(Vec::new())));
    clock.set(1000.0);
    let server = rt
        .block_on(CenterServer::start_with_clock(
            center,
            &storey_center::hash_token("operator-token-123"),
            Arc::new(Inbox(inbox.clone())),
            Vec::new(),
            "127.0.0.1:0".parse().unwrap(),
            Clock::Manual(clock.clone()),
        ))
        .unwrap();
    server
        .with_center(|c| {
            c.add_robot("r1", "tok", 1000.0)?;
            let a = c.add_recipient("Ann", "101", "ann@example.org", 1000.0)?;
            let b = c.add_recipient("Bo", "102", "bo@example.org", 1000.0)?;
            c.add_parcel("P1", a, 1000.0)?;
            c.add_parcel("P2", b, 1000.0)
        })
        .unwrap();
    // A wrong token is refused on hello.
    let mut bad = server.connect_local();
    assert!(!bad.send(&RobotLink::new("r1", "nope").connect()[0]));
    assert!(bad.receive()[0].contains("401"));
    let mut robot = server.connect_local();
    let mut link = RobotLink::new("r1", "tok");
    for f in link.connect() {
        assert!(robot.send(&f));
    }
    assert!(matches!(msgs(&mut link, robot.receive())[..], [CenterMsg::Welcome { last_seq: 0 }]));
    robot.send(&link.send(RobotMsg::Departure));
    let got = msgs(&mut link, robot.receive());
    let stops = match &got[..] {
        [CenterMsg::Ack { seq: 1, duplicate: false }, CenterMsg::Tour { stops, .. }] => stops.clone(),
        other => panic!("{other:?}"),
    };
    assert_eq!(stops.iter().map(|s| s.room.as_str()).collect::<Vec<_>>(), ["101", "102"]);
    // At Ann's door: the notice is handed to the notifier only by housekeeping.
    robot.send(&link.send(RobotMsg::Arrived { parcel: "P1".into() }));
    assert!(inbox.lock().unwrap().is_empty());
    server.housekeeping();
    let notice: serde_json::Value = serde_json::from_str(&inbox.lock().unwrap()[0]).unwrap();
    let page = notice["link"].as_str().unwrap().to_owned();
    assert!(page.starts_with(&server.url()), "{page}");
    // Ann presses the button on the real page: the robot's channel has the answer when
    // the request returns.
    ureq::post(&format!("{page}/here")).send_empty().unwrap();
    let got = msgs(&mut link, robot.receive());
    assert!(got.contains(&CenterMsg::OpenBox { parcel: "P1".into() }), "{got:?}");
    robot.send(&link.send(RobotMsg::Delivered { parcel: "P1".into() }));
    // At Bo's door: Bo does not answer. Not absent at 29 s on the manual clock, absent at 30.
    robot.send(&link.send(RobotMsg::Arrived { parcel: "P2".into() }));
    clock.set(1029.0);
    server.housekeeping();
    assert!(!msgs(&mut link, robot.receive()).iter().any(|m| matches!(m, CenterMsg::RecipientAbsent { .. })));
    clock.set(1030.0);
    server.housekeeping();
    let got = msgs(&mut link, robot.receive());
    assert!(got.contains(&CenterMsg::RecipientAbsent { parcel: "P2".into() }), "{got:?}");
    assert_eq!(link.pending(), 0, "every message acknowledged");
    // Dropping the connection disconnects the robot: the center's answers wait for the next
    // hello (its welcome).
    drop(robot);
    let mut again = server.connect_local();
    let mut fresh = RobotLink::new("r1", "tok");
    for f in fresh.connect() {
        again.send(&f);
    }
    let got = msgs(&mut fresh, again.receive());
    assert!(matches!(got[0], CenterMsg::Welcome { last_seq: 4 }), "{got:?}");
    assert!(got.contains(&CenterMsg::RecipientAbsent { parcel: "P2".into() }), "{got:?}");
    rt.block_on(server.shutdown());
}
