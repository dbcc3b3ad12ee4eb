//! The center's logic over a real SQLite file: a tour from departure to return with a
//! recipient who answers and one who does not, resent robot messages applied once, and a
//! robot refused another robot's parcel.

use storey_center::center::{AsGiven, Center, CenterError, CenterOptions};
use storey_center::domain::ParcelState;
use storey_center::link::{CenterMsg, Envelope, RobotMsg};
use storey_center::store::SqliteStore;

fn msg(robot: &str, seq: u64, m: RobotMsg) -> Envelope {
    Envelope { robot: robot.into(), seq, msg: m }
}

fn link_token(c: &Center) -> Vec<String> {
    c.store
        .outbox()
        .unwrap()
        .iter()
        .map(|o| {
            let v: serde_json::Value = serde_json::from_str(&o.body).unwrap();
            v["link"].as_str().unwrap().rsplit('/').next().unwrap().to_string()
        })
        .collect()
}

#[test]
fn a_tour_runs_from_departure_to_return_and_every_change_is_audited() {
    let dir = tempfile::tempdir().unwrap();
    let store = SqliteStore::open(&dir.path().join("center.sqlite")).unwrap();
    let options = CenterOptions { absent_timeout_s: 60.0, ..CenterOptions::default() };
    let mut c = Center::new(Box::new(store), options, Box::new(AsGiven)).unwrap();
    let kim = c.add_recipient("Kim", "704", "+82-10-0000-0001", 0.0).unwrap();
    let lee = c.add_recipient("Lee", "405", "+82-10-0000-0002", 0.0).unwrap();
    c.add_parcel("P1", kim, 0.0).unwrap();
    c.add_parcel("P2", lee, 0.0).unwrap();
    c.add_robot("r1", "t1", 0.0).unwrap();
    c.add_robot("r2", "t2", 0.0).unwrap();
    assert!(c.robot_token_ok("r1", "t1").unwrap() && !c.robot_token_ok("r1", "t2").unwrap());

    // Departure: a tour of both parcels, in order, en route.
    let out = c.robot_message(&msg("r1", 1, RobotMsg::Departure), 10.0).unwrap();
    let tour = out.to_robots.iter().find_map(|(_, m)| match m {
        CenterMsg::Tour { stops, .. } => Some(stops.clone()),
        _ => None,
    });
    let stops = tour.expect("a tour");
    assert_eq!(stops.iter().map(|s| s.room.as_str()).collect::<Vec<_>>(), ["704", "405"]);
    assert!(c.store.parcels().unwrap().iter().all(|p| p.state == ParcelState::EnRoute));
    // The same departure resent (its ack was lost): acknowledged again, no second tour.
    let again = c.robot_message(&msg("r1", 1, RobotMsg::Departure), 11.0).unwrap();
    assert_eq!(again.to_robots[0], ("r1".to_string(), CenterMsg::Ack { seq: 1, duplicate: true }));
    assert!(matches!(&again.to_robots[1].1, CenterMsg::Tour { stops: s, .. } if s == &stops), "the tour again");
    assert_eq!(c.store.tours().unwrap().len(), 1);
    // Another robot may not touch r1's parcels.
    let e = c.robot_message(&msg("r2", 1, RobotMsg::Arrived { parcel: "P1".into() }), 12.0).unwrap_err();
    assert!(matches!(e, CenterError::Store(_)) && e.status() == 403, "{e}");

    // At 704: the recipient is texted a link and says "I'm at the door": open the box.
    c.robot_message(&msg("r1", 2, RobotMsg::Arrived { parcel: "P1".into() }), 100.0).unwrap();
    let links = link_token(&c);
    assert_eq!(links.len(), 1);
    let open = c.recipient_answer(&links[0], true, 110.0).unwrap();
    assert_eq!(open.to_robots, [("r1".to_string(), CenterMsg::OpenBox { parcel: "P1".into() })]);
    assert_eq!(c.recipient_answer(&links[0], true, 111.0).unwrap_err().status(), 403, "a link works once");
    c.robot_message(&msg("r1", 3, RobotMsg::Delivered { parcel: "P1".into() }), 120.0).unwrap();

    // At 405 nobody answers: absent after the timeout, then back to the station.
    c.robot_message(&msg("r1", 4, RobotMsg::Arrived { parcel: "P2".into() }), 200.0).unwrap();
    assert!(c.tick(259.0).unwrap().to_robots.is_empty());
    let absent = c.tick(260.0).unwrap();
    assert_eq!(absent.to_robots, [("r1".to_string(), CenterMsg::RecipientAbsent { parcel: "P2".into() })]);
    let late = link_token(&c)[1].clone();
    assert!(c.recipient_answer(&late, true, 261.0).is_err(), "too late to answer");
    c.robot_message(&msg("r1", 5, RobotMsg::Returned { parcel: "P2".into() }), 400.0).unwrap();

    let states: Vec<(String, ParcelState)> = c.store.parcels().unwrap().into_iter().map(|p| (p.id, p.state)).collect();
    assert_eq!(states, [("P1".into(), ParcelState::Delivered), ("P2".into(), ParcelState::Returned)]);
    assert_eq!(c.store.tours().unwrap()[0].state, "done");
    // The audit log tells each parcel's whole life, in order, with its causes.
    let log = c.store.audit(0).unwrap();
    let life = |id: &str| -> Vec<String> {
        log.iter().filter(|a| a.entity == "parcel" && a.entity_id == id).map(|a| a.to.clone()).collect()
    };
    assert_eq!(life("P1"), ["received", "loaded", "en_route", "arrived", "delivered"]);
    assert_eq!(life("P2"), ["received", "loaded", "en_route", "arrived", "absent", "returned"]);
    assert!(log.iter().any(|a| a.cause == "absent timeout"));
    assert!(log.windows(2).all(|w| w[0].id < w[1].id && w[0].t_s <= w[1].t_s));
    // A delivered parcel cannot go back on the road.
    let e = c.robot_message(&msg("r1", 6, RobotMsg::Returned { parcel: "P1".into() }), 401.0).unwrap_err();
    assert!(e.status() == 403 || e.status() == 409, "{e}");
}

#[test]
fn bad_operator_input_is_refused_with_the_field() {
    let mut c =
        Center::new(Box::new(SqliteStore::memory().unwrap()), CenterOptions::default(), Box::new(AsGiven)).unwrap();
    for (name, room, contact, needle) in [
        ("", "704", "x", "name"),
        ("Kim", "7 04", "x", "room"),
        ("Kim", "704", "a\u{7}b", "contact"),
        (&"k".repeat(101) as &str, "704", "x", "name"),
    ] {
        let e = c.add_recipient(name, room, contact, 0.0).unwrap_err();
        assert_eq!(e.status(), 400);
        assert!(e.to_string().contains(needle), "{e}");
    }
    assert_eq!(c.add_parcel("P1", 99, 0.0).unwrap_err().status(), 404);
    let kim = c.add_recipient("Kim", "704", "x", 0.0).unwrap();
    c.add_parcel("P1", kim, 0.0).unwrap();
    assert_eq!(c.add_parcel("P1", kim, 0.0).unwrap_err().status(), 409);
    assert_eq!(c.add_parcel("P/1", kim, 0.0).unwrap_err().status(), 400);
}
