//! Delivering with the control center (seed paper IV.D.3; issue 23): the robot, docked
//! and loaded at building B's station, reports its departure to the real center (SQLite
//! file, HTTP server on loopback), drives the tour it is given, reports each arrival and
//! waits; simulated recipients answer through the recipient page's HTTP endpoint (or do
//! not); the robot opens its box, reports the parcel delivered, or keeps it and returns it
//! to the station. Truth: the recipients' scripted answers and the center's database.

use storey::desk::{Answer, Desk, DeskOptions, ParcelTally};
use storey::harness::{Harness, HarnessOptions};
use storey_center::domain::ParcelState;
use storey_sim::{BuildingSpec, LidarModel, Sim};
use storey_task::{DeliveryPhase, Reason, RobotConfig, RobotEvent, StateKind, TaskState};

mod common;

fn docked_robot() -> Harness {
    let map = common::surveyed("B");
    let mut sim = Sim::new(BuildingSpec::builtin("B").expect("built-in"));
    sim.people.clear();
    let options =
        HarnessOptions { lidar: LidarModel::os1_64(512), robot: RobotConfig::default(), ..HarnessOptions::default() };
    let mut h = Harness::new(sim, map, options).expect("harness");
    let yaw = h.sim().world.dock.as_ref().expect("dock").pose[2] + std::f64::consts::PI;
    h.start_at("dock", yaw).expect("start");
    h.robot.start_docked().expect("docked");
    h
}

fn desk(h: &Harness, absent_timeout_s: f64) -> Desk {
    let options = DeskOptions { absent_timeout_s, ..DeskOptions::default() };
    Desk::start(h.robot.graph(), "dock", Vec::new(), options).expect("center")
}

/// Steps until the robot is back in the station after `tours` tours.
fn run_tours(h: &mut Harness, tours: usize, max_s: f64) {
    if let Err(e) = h.run_tours(tours, max_s, |_| Ok(())) {
        panic!("{e:#}; {:?}; {:?}", h.transitions, h.desk.as_ref().map(|d| &d.log));
    }
}

fn count(h: &Harness, reason: Reason) -> usize {
    h.transitions.iter().filter(|(_, e)| matches!(e, RobotEvent::Transition { reason: r, .. } if *r == reason)).count()
}

fn collisions(h: &Harness) -> usize {
    h.sim().robot.as_ref().map_or(usize::MAX, |r| r.collisions)
}

#[test]
fn a_tour_delivers_to_the_recipient_at_the_door_and_brings_back_the_absent_ones() {
    let mut h = docked_robot();
    let mut d = desk(&h, 40.0);
    let now = h.sim().time;
    for (p, room) in [("P1", "808"), ("P2", "803"), ("P3", "808")] {
        d.add_parcel(p, room, now).expect("parcel");
    }
    d.force("P1", Answer::Here(6.0));
    d.force("P2", Answer::NotHere(4.0));
    d.force("P3", Answer::Silent);
    h.attach_desk(d);
    h.queue_parcels(3);
    run_tours(&mut h, 1, 900.0);
    let desk = h.desk.as_ref().expect("desk");
    let tally = desk.tally().expect("tally");
    assert_eq!(tally, ParcelTally { delivered: 1, absent_returned: 2, lost: 0 }, "{:?}", desk.log);
    let parcels = desk.parcels().expect("parcels");
    let state = |id: &str| parcels.iter().find(|p| p.id == id).map(|p| p.state);
    assert_eq!(state("P1"), Some(ParcelState::Delivered));
    assert_eq!(state("P2"), Some(ParcelState::Returned));
    assert_eq!(state("P3"), Some(ParcelState::Returned));
    // The center's records carry dates (its clock is the simulation's from the harness's
    // epoch, as the elevator bank's is), not seconds from 1970.
    assert!(parcels.iter().all(|p| p.updated_s > storey::harness::EPOCH_UNIX_S), "{parcels:?}");
    // Three doors (two of them the same room, in turn), one handover, two absences (one
    // said so, one by the center's timeout).
    assert_eq!(count(&h, Reason::AtDoor), 3, "{:?}", h.transitions);
    assert_eq!(count(&h, Reason::RecipientHere), 1);
    assert_eq!(count(&h, Reason::ParcelTaken), 1);
    assert_eq!(count(&h, Reason::RecipientAbsent), 2);
    let entered: Vec<StateKind> = h
        .transitions
        .iter()
        .filter_map(|(_, e)| match e {
            RobotEvent::Transition { to: to @ StateKind::Delivering(_), .. } => Some(*to),
            _ => None,
        })
        .collect();
    assert!(entered.contains(&StateKind::Delivering(DeliveryPhase::BoxOpen)));
    // The silent recipient's parcel waited the absent timeout at its door.
    let at = |reason: Reason, n: usize| {
        h.transitions
            .iter()
            .filter(|(_, e)| matches!(e, RobotEvent::Transition { reason: r, .. } if *r == reason))
            .nth(n)
            .map(|x| x.0)
    };
    let silent_wait = at(Reason::RecipientAbsent, 1).expect("second absence") - at(Reason::AtDoor, 2).expect("door 3");
    assert!((39.9..42.0).contains(&silent_wait), "waited {silent_wait:.1} s for the silent recipient");
    // Waiting at the silent recipient's door the robot registers a sweep about once a
    // second (task.update_*), the pose held by odometry in between, within 5 cm of the truth.
    let (from, to) = (at(Reason::AtDoor, 2).expect("door 3"), at(Reason::RecipientAbsent, 1).expect("absent"));
    let waiting: Vec<_> = h.samples.iter().filter(|s| s.time > from + 0.5 && s.time < to - 0.5).collect();
    let registered = waiting.iter().filter(|s| s.times.total() > 0.0).count();
    eprintln!(
        "waiting: {} sweeps, {registered} registered, {} accepted, {} high",
        waiting.len(),
        waiting.iter().filter(|s| s.accepted).count(),
        waiting.iter().filter(|s| s.high_confidence).count()
    );
    let span = to - from;
    assert!(waiting.len() as f64 > span * 5.0, "{} sweeps in {span:.0} s", waiting.len());
    assert!((registered as f64) < span * 1.2 + 2.0, "{registered} of {} sweeps registered", waiting.len());
    assert!(waiting.iter().all(|s| s.err_m < 0.05), "{:?}", waiting.iter().map(|s| s.err_m).fold(0.0, f64::max));
    assert_eq!(h.robot.deliveries().delivered, 1);
    assert_eq!(h.robot.deliveries().returned, 2);
    assert_eq!(collisions(&h), 0);
}

#[test]
fn a_center_restart_while_the_robot_waits_at_a_door_loses_nothing() {
    let mut h = docked_robot();
    let mut d = desk(&h, 60.0);
    let now = h.sim().time;
    d.add_parcel("Q1", "805", now).expect("parcel");
    d.add_parcel("Q2", "810", now).expect("parcel");
    d.force("Q1", Answer::Here(3.0));
    d.force("Q2", Answer::Here(3.0));
    h.attach_desk(d);
    h.queue_parcels(2);
    let (mut restarted, mut at_door) = (false, None);
    h.run_tours(1, 900.0, |h| {
        let now = h.sim().time;
        if at_door.is_none() && matches!(h.robot.state(), TaskState::Delivering { .. }) {
            at_door = Some(now);
        }
        if !restarted && at_door.is_some_and(|t| now - t > 1.0) {
            // Down for 15 s from 1 s after the arrival: the recipient's press (3 s after
            // the notice) fails and is tried again, the robot's messages wait.
            h.desk.as_mut().expect("desk").restart(now, 15.0)?;
            restarted = true;
        }
        Ok(())
    })
    .expect("back in the station");
    assert!(restarted);
    let desk = h.desk.as_ref().expect("desk");
    assert_eq!(
        desk.tally().expect("tally"),
        ParcelTally { delivered: 2, absent_returned: 0, lost: 0 },
        "{:?}",
        desk.log
    );
    assert!(desk.log.iter().any(|(_, m)| m.contains("started again")), "{:?}", desk.log);
    assert!(desk.log.iter().any(|(_, m)| m.contains(": the page did not load")), "{:?}", desk.log);
    // Each parcel arrived and was delivered once in the center's record, whatever was resent.
    let audit = desk.audit().expect("audit");
    for p in ["Q1", "Q2"] {
        for to in ["arrived", "delivered"] {
            let n = audit.iter().filter(|e| e.entity == "parcel" && e.entity_id == p && e.to == to).count();
            assert_eq!(n, 1, "{p} {to}: {audit:?}");
        }
    }
    assert_eq!(count(&h, Reason::ParcelTaken), 2, "{:?}", h.transitions);
    assert_eq!(collisions(&h), 0);
}
