//! The elevator task of seed paper Fig. 9 on the simulator (issue 22): the robot calls a
//! car through the elevator API, boards it, is carried by it, backs out at the target floor
//! and drives on. The harness carries the API's frames to the simulated bank (a `Service`
//! over the simulator's cars); the truth (contacts, floors, poses) is the simulator's.

use std::time::Duration;
use storey::harness::{Harness, HarnessOptions, stats};
use storey_elevator::bridge::BankLink;
use storey_elevator::{Event, Fault, LiftEvent};
use storey_sim::{BuildingSpec, LidarModel, Sim};
use storey_task::{
    BlockReason, BoardingAim, ElevatorFailure, Reason, RidePhase, RobotConfig, RobotEvent, SegmenterSource, StateKind,
    TaskState,
};

mod common;

fn harness_with(name: &str, people: bool, robot: RobotConfig) -> Harness {
    let map = common::surveyed(name);
    let mut sim = Sim::new(BuildingSpec::resolve(name).expect("building"));
    if !people {
        sim.people.clear();
    }
    let options = HarnessOptions { lidar: LidarModel::os1_64(512), robot, ..HarnessOptions::default() };
    Harness::new(sim, map, options).expect("harness")
}

fn harness(name: &str, people: bool) -> Harness {
    harness_with(name, people, RobotConfig::default())
}

/// The states the robot went through, in order (repeats folded).
fn states(h: &Harness) -> Vec<StateKind> {
    let mut out: Vec<StateKind> = Vec::new();
    for (_, e) in &h.transitions {
        if let RobotEvent::Transition { to, .. } = e
            && out.last() != Some(to)
        {
            out.push(*to);
        }
    }
    out
}

fn reasons(h: &Harness) -> Vec<Reason> {
    h.transitions
        .iter()
        .filter_map(|(_, e)| match e {
            RobotEvent::Transition { reason, .. } => Some(reason.clone()),
            _ => None,
        })
        .collect()
}

/// When the robot first changed state for `reason` (simulation s).
fn when(h: &Harness, reason: Reason) -> Option<f64> {
    h.transitions
        .iter()
        .find(|(_, e)| matches!(e, RobotEvent::Transition { reason: r, .. } if *r == reason))
        .map(|x| x.0)
}

fn collisions(h: &Harness) -> usize {
    h.sim().robot.as_ref().map_or(usize::MAX, |r| r.collisions)
}

/// Steps towards `goal` until arrived, blocked or `max_s` passed, calling `each` after
/// every cycle (a test's script).
fn run(h: &mut Harness, goal: &str, max_s: f64, mut each: impl FnMut(&mut Harness)) -> TaskState {
    h.robot.go_to(goal).expect("goal");
    let t0 = h.sim().time;
    while h.sim().time - t0 < max_s {
        h.cycle().expect("cycle");
        each(h);
        if let s @ (TaskState::Arrived { .. } | TaskState::Blocked { .. }) = h.robot.state() {
            return s.clone();
        }
    }
    h.robot.state().clone()
}

/// Whether the robot's call is now in `phase`.
fn in_phase(h: &Harness, phase: RidePhase) -> bool {
    matches!(h.robot.state(), TaskState::Elevator { phase: p, .. } if *p == phase)
}

/// The deck areas the bank gave the robot's calls, in order.
fn decks(h: &Harness) -> Vec<u64> {
    h.elevator_log
        .iter()
        .filter_map(|(_, e)| match e {
            Event::CallState { state, lift_deck: Some(d), .. } if state == "fixed" => Some(*d),
            _ => None,
        })
        .collect()
}

/// The car (index) of deck area `deck`: the site's ids of the simulator's bank, as the
/// service (in process or not) numbers them.
fn lift_of(h: &mut Harness, deck: u64) -> usize {
    let layout = storey_elevator::Bank::layout(&*h.sim());
    storey_elevator::Site::new(h.options.site.clone(), &layout).lift_of_deck(deck).expect("a deck of the bank")
}

/// The ride's phases in Fig. 9's order once each, one ride, no contact, on floor 4.
fn assert_one_ride_to_floor_4(h: &Harness) {
    use RidePhase::*;
    let ride: Vec<StateKind> = states(h).into_iter().filter(|k| matches!(k, StateKind::Elevator(_))).collect();
    let want: Vec<StateKind> =
        [Calling, Waiting, Boarding, Aboard, Riding, Exiting, Settling].into_iter().map(StateKind::Elevator).collect();
    assert_eq!(ride, want, "{:?}", h.transitions);
    assert_eq!((h.rides, collisions(h)), (1, 0));
    assert_eq!(h.sim().robot.as_ref().map(|r| r.floor), Some(3), "on floor 4");
}

#[test]
fn a_ride_from_8_to_4_in_an_empty_building_b() {
    let mut h = harness("B", false);
    h.start_at("805", 0.0).expect("start");
    h.go_to("404").expect("404");
    assert_one_ride_to_floor_4(&h);
    assert_the_cars_events_and_the_arrival(&mut h);
}

/// The allocated car's events as the robot received them, in order (opened at 8, area
/// 8000, closed, moved down, opened at 4, area 4000), and the robot localized on floor 4
/// within 0.1 m of the truth within 5 s of the exit.
fn assert_the_cars_events_and_the_arrival(h: &mut Harness) {
    let first = decks(h)[0];
    let lift = lift_of(h, first) as u64 + 1;
    let mut seen: Vec<String> = Vec::new();
    for (_, e) in &h.elevator_log {
        let s = match e {
            Event::Lift { lift_id, event: LiftEvent::Doors { landing, state }, .. } if *lift_id == lift => {
                format!("{state}@{landing}")
            }
            Event::Lift { lift_id, event: LiftEvent::Position { moving_state, dir, .. }, .. } if *lift_id == lift => {
                format!("{moving_state}:{dir}")
            }
            _ => continue,
        };
        if seen.last() != Some(&s) {
            seen.push(s);
        }
    }
    let order = ["OPENED@8000", "CLOSED@8000", "DOWN", "OPENED@4000"];
    let mut at = 0;
    for s in &seen {
        if at < order.len() && s.contains(order[at]) {
            at += 1;
        }
    }
    assert_eq!(at, order.len(), "the car's events {seen:?}");
    // Localized on floor 4 within 0.1 m of the truth within 5 s of the exit.
    let exit = when(h, Reason::Exited).expect("exited");
    let after: Vec<_> = h.samples.iter().filter(|s| s.time > exit + 5.0).collect();
    assert!(!after.is_empty());
    let worst = after.iter().map(|s| s.err_m).fold(0.0, f64::max);
    assert!(worst <= 0.1, "error after the exit {worst:.3} m");
    let s = stats(h.samples.iter());
    assert!(s.mean_m <= 0.05, "mean {:.3} m", s.mean_m);
}

/// One cycle of a move into or out of a car: the phase, the time since the previous
/// cycle, and the commanded `(v, w)` before and now.
type DoorMove = (RidePhase, f64, [f64; 2], [f64; 2]);

/// The commands of a ride 8 -> 4 while the robot drives into and out of the car.
fn door_moves(controller: storey_task::ControllerKind) -> (RobotConfig, Vec<DoorMove>) {
    let mut config = RobotConfig { controller, ..RobotConfig::default() };
    config.elevator.aim = BoardingAim::Map;
    let mut h = harness_with("B", false, config.clone());
    h.start_at("805", 0.0).expect("start");
    let mut out = Vec::new();
    let (mut last, mut t_last) = ([0.0; 2], 0.0);
    let end = run(&mut h, "404", 900.0, |h| {
        let (t, c) = {
            let sim = h.sim();
            (sim.time, sim.robot.as_ref().map_or([0.0; 2], |r| [r.command.0, r.command.1]))
        };
        if let TaskState::Elevator { phase: p @ (RidePhase::Boarding | RidePhase::Exiting), .. } = h.robot.state() {
            out.push((*p, t - t_last, last, c));
        }
        (last, t_last) = (c, t);
    });
    assert!(matches!(end, TaskState::Arrived { .. }), "{end:?}");
    assert_eq!((h.rides, collisions(&h)), (1, 0));
    (config, out)
}

/// Issue 19/22: with the timed elastic band (the default controller) the moves into and
/// out of the car are the band's: in reverse out of it (Fig. 15 f-h), within the band's
/// speed and acceleration limits at every cycle. Pure pursuit cannot drive backwards, so
/// with it the robot makes those moves straight itself, at the door speed from one cycle
/// to the next: more than the acceleration limit (what tells the two apart here).
#[test]
fn the_moves_into_and_out_of_the_car_are_the_bands() {
    use storey_task::ControllerKind;
    let (config, moves) = door_moves(ControllerKind::Teb);
    let t = &config.teb;
    let exits: Vec<_> = moves.iter().filter(|m| m.0 == RidePhase::Exiting).collect();
    assert!(moves.iter().any(|m| m.0 == RidePhase::Boarding && m.3[0] > 0.1), "drove in");
    assert!(exits.iter().any(|m| m.3[0] < -0.1), "drove out in reverse");
    assert!(exits.iter().all(|m| m.3[0] <= 1e-9), "never forwards out of it");
    for (phase, dt, before, c) in &moves {
        let ctx = format!("{phase:?}: {before:?} -> {c:?} in {dt:.2} s");
        assert!(c[0] <= t.v_max_mps + 1e-9 && c[0] >= -t.v_max_reverse_mps - 1e-9, "{ctx}");
        assert!((c[0] - before[0]).abs() <= t.a_max_mps2 * dt + 1e-6, "{ctx}");
        assert!((c[1] - before[1]).abs() <= t.alpha_max_rps2 * dt + 1e-6, "{ctx}");
    }
    let (config, moves) = door_moves(ControllerKind::PurePursuit);
    let a = config.teb.a_max_mps2;
    let jumps = moves.iter().filter(|(_, dt, before, c)| (c[0] - before[0]).abs() > a * dt + 1e-6).count();
    assert!(jumps > 0, "the straight moves jump to the door speed");
}

/// Issue 17: which car a node is of is the map's data (`storey:car`), not its name. The
/// survey's bundle with the names that carry a car and a floor (`A1@8`, `A1-hall@8`)
/// renamed to another convention (`Lift A1, level 8`) and the halls unnamed: the robot
/// rides 8 -> 4 as on the original map.
#[test]
fn a_map_whose_names_follow_another_convention_still_rides() {
    let dir = tempfile::tempdir().expect("temp dir");
    for entry in std::fs::read_dir(common::surveyed("B")).expect("bundle") {
        let path = entry.expect("entry").path();
        std::fs::copy(&path, dir.path().join(path.file_name().expect("name"))).expect("copy");
    }
    let osm = dir.path().join("graph.osm");
    let text = std::fs::read_to_string(&osm).expect("graph.osm");
    let (mut halls, mut stops) = (0, 0);
    let renamed: Vec<String> = text
        .lines()
        .filter_map(|l| {
            let Some(v) = l.trim().strip_prefix("<tag k=\"name\" v=\"").and_then(|v| v.strip_suffix("\"/>")) else {
                return Some(l.to_owned());
            };
            let Some((car, floor)) = v.split_once('@') else { return Some(l.to_owned()) };
            if car.ends_with("-hall") {
                halls += 1;
                None
            } else {
                stops += 1;
                Some(l.replace(v, &format!("Lift {car}, level {floor}")))
            }
        })
        .collect();
    assert_eq!((halls, stops), (16, 16), "two cars on eight floors");
    std::fs::write(&osm, renamed.join("\n")).expect("write graph.osm");
    let mut sim = Sim::new(BuildingSpec::builtin("B").expect("built-in"));
    sim.people.clear();
    let options = HarnessOptions { lidar: LidarModel::os1_64(512), ..HarnessOptions::default() };
    let mut h = Harness::new(sim, dir.path(), options).expect("harness on the renamed map");
    h.start_at("805", 0.0).expect("start");
    h.go_to("404").expect("404");
    assert_one_ride_to_floor_4(&h);
}

/// Rides 805 -> 404 on a copy of the survey's bundle whose stops `A1@8` and `A2@8` are
/// moved `shift_m` along their doors (a survey error), boarding by `aim`. Returns the
/// robot's true distance from the axis of the car it rides (m) and the detections it
/// reported.
fn board_off_axis(aim: BoardingAim, segmenter: SegmenterSource, shift_m: f64) -> (f64, Vec<RobotEvent>) {
    let dir = tempfile::tempdir().expect("temp dir");
    for entry in std::fs::read_dir(common::surveyed("B")).expect("bundle") {
        let path = entry.expect("entry").path();
        std::fs::copy(&path, dir.path().join(path.file_name().expect("name"))).expect("copy");
    }
    let bundle = storey_map::Bundle::load(dir.path()).expect("bundle");
    let mut graph = bundle.graph.clone();
    let floor = graph.floor("8").expect("floor 8");
    // The doors run along the building's x: that direction in floor 8's map frame.
    let truth = storey::harness::read_truth(dir.path()).expect("truth");
    let t = truth.iter().find(|(n, _)| n == "8").expect("floor 8's truth").1;
    let along = t.rotation.inverse() * nalgebra::Vector3::new(shift_m, 0.0, 0.0);
    for car in ["A1", "A2"] {
        let stop = graph.car_stop(car, floor).expect("the car's stop on 8");
        graph.nodes[stop].position[0] += along.x;
        graph.nodes[stop].position[1] += along.y;
    }
    let p = &bundle.manifest.projection;
    let projection = storey_map::Projection { lat0: p.lat0, lon0: p.lon0 };
    let osm = storey_map::write_osm(&storey_map::osm_from_graph(&graph, &projection));
    std::fs::write(dir.path().join(&bundle.manifest.graph), osm).expect("graph.osm");
    let mut config = RobotConfig::default();
    config.elevator.aim = aim;
    config.elevator.segmenter = segmenter;
    // Both cars wait on floor 1, so the robot looks at a shut door on 8.
    let mut spec = BuildingSpec::builtin("B").expect("built-in");
    spec.elevators[0].cars[1].start_floor = "1".into();
    let mut sim = Sim::new(spec);
    sim.people.clear();
    let options = HarnessOptions { lidar: LidarModel::os1_64(512), robot: config, ..HarnessOptions::default() };
    let mut h = Harness::new(sim, dir.path(), options).expect("harness on the shifted map");
    h.start_at("805", 0.0).expect("start");
    let (mut off, mut seen) = (None, Vec::new());
    let end = run(&mut h, "404", 900.0, |h| {
        if off.is_none() && in_phase(h, RidePhase::Riding) {
            let sim = h.sim();
            let r = sim.robot.as_ref().expect("the robot");
            let car = sim.car_under(r.floor, r.pose).expect("the robot rides a car");
            let c = &sim.world.cars[car];
            off = Some((r.pose[0] - 0.5 * (c.rect[0] + c.rect[2])).abs());
        }
        if let Some(o) = h.last_output() {
            seen.extend(o.diagnostics.events.iter().filter(|e| matches!(e, RobotEvent::ElevatorSeen { .. })).cloned());
        }
    });
    assert!(matches!(end, TaskState::Arrived { .. }), "{aim:?}: {end:?}, seen {seen:?}");
    assert_eq!((h.rides, collisions(&h)), (1, 0), "{aim:?}");
    (off.expect("rode"), seen)
}

/// Boarding by the camera (`elevator.aim = "camera"`, seed paper IV.C.1-2 and Fig. 6):
/// from 0.6 m behind the hall node the robot looks at the car's shut mirror door. Its
/// front image's labels fused with a LiDAR sweep give the door (its pixels and the
/// robot's reflection in it, one surface) and the reflection, which the mirror rule
/// accepts near the car's node; the aim is the door's centre moved in square to the
/// mirror, to the map's depth. With the map's car nodes 0.4 m off along the doors,
/// boarding by the map ends 0.25 m off the car's axis (the region's nearest point to the
/// wrong centre); by the camera, 0.04 m (measured), with the labels of storey's own
/// network (the default `elevator.segmenter`) and with the simulator's true labels and a
/// network's error model (`External`, which the harness then gives).
#[test]
fn boarding_by_the_camera_aims_at_the_door_it_sees_not_a_wrong_map_node() {
    let (by_map, none) = board_off_axis(BoardingAim::Map, SegmenterSource::Builtin, 0.4);
    assert!(none.is_empty(), "no look when boarding by the map");
    assert!(by_map > 0.2, "the map's error shows: {by_map:.3} m");
    for segmenter in [SegmenterSource::Builtin, SegmenterSource::External] {
        let (by_camera, seen) = board_off_axis(BoardingAim::Camera, segmenter.clone(), 0.4);
        assert!(
            seen.iter()
                .any(|e| matches!(e, RobotEvent::ElevatorSeen { p_reflected_robot: Some(_), accepted: true, .. })),
            "{segmenter:?}: the reflection seen and accepted: {seen:?}"
        );
        eprintln!(
            "off the car's axis aboard: by the map {by_map:.3} m, by the camera ({segmenter:?}) {by_camera:.3} m"
        );
        assert!(by_camera < 0.1, "{segmenter:?}: the camera keeps the robot on the axis: {by_camera:.3} m");
    }
}

#[test]
fn a_ride_from_3_to_1_in_building_a() {
    let mut h = harness("A", false);
    h.start_at("305", 0.0).expect("start");
    h.go_to("102").expect("102");
    assert_eq!((h.rides, collisions(&h)), (1, 0));
    assert!(reasons(&h).contains(&Reason::DoorsClosed));
    let s = stats(h.samples.iter());
    assert!(s.mean_m <= 0.05, "mean {:.3} m", s.mean_m);
}

#[test]
fn a_person_in_the_way_makes_the_robot_let_the_car_go_and_call_again() {
    let mut h = harness("B", false);
    h.start_at("805", 0.0).expect("start");
    // Someone stands in the middle of car A2 (it waits at 8: the bank gives it first).
    let a2 = h.sim().world.cars.iter().position(|c| c.name == "A2").expect("A2");
    let r = h.sim().world.cars[a2].rect;
    let person = h.sim_mut().add_person(7, [0.5 * (r[0] + r[2]), 0.5 * (r[1] + r[3])]);
    let mut sent = false;
    let end = run(&mut h, "404", 900.0, |h| {
        if !sent && when(h, Reason::WayBlocked).is_some() {
            h.sim_mut().send_person(person, "809").expect("away");
            sent = true;
        }
    });
    assert!(matches!(end, TaskState::Arrived { .. }), "{end:?} {:?}", h.transitions);
    let why = reasons(&h);
    assert!(why.contains(&Reason::WayBlocked) && why.contains(&Reason::BackedOut), "{why:?}");
    assert!(decks(&h).len() >= 2, "called again");
    assert_eq!((h.rides, collisions(&h)), (1, 0));
}

#[test]
fn a_cancelled_call_is_made_again() {
    let mut h = harness("B", false);
    h.start_at("805", 0.0).expect("start");
    h.with_service(|s| s.inject(Fault::CancelNextCall)).expect("the service in process");
    let end = run(&mut h, "404", 900.0, |_| {});
    assert!(matches!(end, TaskState::Arrived { .. }), "{end:?}");
    let cancelled = h.elevator_log.iter().any(|(_, e)| {
        matches!(e, Event::CallState { state, cancel_reason: Some(r), .. } if state == "cancelled" && r == "no_lifts_available")
    });
    assert!(cancelled && reasons(&h).contains(&Reason::CallCancelled));
    assert_eq!((h.rides, collisions(&h)), (1, 0));
}

#[test]
fn a_car_out_of_service_sends_the_robot_to_the_other_car() {
    let mut h = harness("B", false);
    h.start_at("805", 0.0).expect("start");
    let mut broken = None;
    let end = run(&mut h, "404", 900.0, |h| {
        if broken.is_none()
            && in_phase(h, RidePhase::Waiting)
            && let Some(&d) = decks(h).first()
        {
            let lift = lift_of(h, d);
            h.with_service(|s| s.inject(Fault::OutOfService { lift })).expect("the service in process");
            broken = Some(d);
        }
    });
    assert!(matches!(end, TaskState::Arrived { .. }), "{end:?}");
    let d = decks(&h);
    assert!(d.len() >= 2 && d[1] != d[0], "the second call went to the other car: {d:?}");
    assert_eq!((h.rides, collisions(&h)), (1, 0));
}

/// Something covers the LiDAR as the robot stands at floor 4's hall after backing out (a
/// coat against its window), for 20 s: no settling sweep registers, so the robot stops,
/// puts its guess at the hall, re-initialises once it sees again, and drives on localized.
#[test]
fn a_robot_not_localized_after_the_exit_stops_and_reinitialises() {
    let mut h = harness("B", false);
    h.start_at("805", 0.0).expect("start");
    let (mut uncover_at, mut moved_while_lost) = (None, 0.0f64);
    let end = run(&mut h, "404", 900.0, |h| {
        let now = h.sim().time;
        if uncover_at.is_none() && in_phase(h, RidePhase::Settling) {
            h.sim_mut().lidar_covered = true;
            uncover_at = Some(now + 20.0);
        }
        if uncover_at.is_some_and(|t| now >= t) {
            h.sim_mut().lidar_covered = false;
        }
        if matches!(h.robot.state(), TaskState::Lost)
            && let Some(v) = h.last_output().map(|o| o.command)
        {
            moved_while_lost = moved_while_lost.max(v.v_mps.abs()).max(v.w_rps.abs());
        }
    });
    assert!(matches!(end, TaskState::Arrived { .. }), "{end:?} {:?}", h.transitions);
    let why = reasons(&h);
    let lost = why.iter().position(|r| *r == Reason::NotConfident).expect("not confident after the exit");
    assert!(why[lost..].contains(&Reason::Localized), "re-initialised: {why:?}");
    let (t_lost, t_uncover) = (when(&h, Reason::NotConfident).unwrap(), uncover_at.unwrap());
    assert!(t_lost < t_uncover, "stopped at {t_lost} s, while still covered (until {t_uncover} s)");
    assert_eq!(moved_while_lost, 0.0, "stood still while not localized");
    assert_eq!((h.rides, collisions(&h)), (1, 0));
    // Localized at the goal: within 0.1 m of the truth.
    let s = stats(h.samples.iter().rev().take(20));
    assert!(s.max_m <= 0.1, "{s:?}");
}

/// Bank L's only car goes out of service while the robot waits for it on floor 1 of the
/// two-bank building: every car of the bank down, the robot's planner closes it, and the
/// robot leaves its call, drives along the corridor to bank M and rides M's car to floor 3.
fn around_a_bank_out_of_service(mut h: Harness) {
    h.start_at("101", 0.0).expect("start");
    let (mut broken, mut banks) = (None, Vec::new());
    let end = run(&mut h, "304", 900.0, |h| {
        if let TaskState::Elevator { ride, .. } = h.robot.state()
            && banks.last() != Some(&ride.bank)
        {
            banks.push(ride.bank.clone());
        }
        if broken.is_none()
            && in_phase(h, RidePhase::Waiting)
            && let Some(&d) = decks(h).first()
        {
            let lift = lift_of(h, d);
            h.with_service(|s| s.inject(Fault::OutOfService { lift })).expect("the service in process");
            broken = Some(lift);
        }
    });
    assert!(matches!(end, TaskState::Arrived { .. }), "{end:?} {:?}", h.transitions);
    assert_eq!(banks, ["L", "M"], "the route went round the bank that was down");
    assert!(reasons(&h).contains(&Reason::BankOutOfService), "{:?}", reasons(&h));
    assert_eq!((h.rides, collisions(&h)), (1, 0));
    assert_eq!(h.sim().robot.as_ref().map(|r| r.floor), Some(2), "on floor 3");
    // The broken car never left floor 1; the robot rode the other.
    let lift = broken.expect("L1 broke while the robot waited");
    assert!(h.sim().elevators.cars[lift].z.abs() < 0.01, "L1 stayed at floor 1");
}

#[test]
fn a_bank_out_of_service_sends_the_robot_through_another_bank() {
    around_a_bank_out_of_service(harness(common::TWO_BANKS, false));
}

/// How far (m) the robot's true centre is past the door line of car `lift` on its floor
/// (negative: still in the hall).
fn past_the_door_m(h: &Harness, lift: usize) -> f64 {
    let sim = h.sim();
    let Some(r) = sim.robot.as_ref() else { return f64::NEG_INFINITY };
    let door = sim.world.cars[lift].door(r.floor);
    -((r.pose[0] - door.center[0]) * door.out[0] + (r.pose[1] - door.center[1]) * door.out[1])
}

/// A person in the car ends the robot's door hold (the API, as an operator's client) and
/// presses the close-door button while the robot boards: with `half_in`, once the
/// robot's true centre is 0.35 m past the door line (more than half way from the hall
/// node, 0.6 m before the door, to the car's centre, 1.1 m in), else as it starts in.
/// The trigger is the robot's true place, not a time, so it means the same whatever the
/// robot does before it starts in (a look by the camera).
fn door_closing(half_in: bool) -> Harness {
    let mut h = harness("B", false);
    h.start_at("805", 0.0).expect("start");
    let other = h.with_service(|s| s.open(vec!["robotcall/storey".into()])).expect("the service in process");
    let mut released = false;
    let end = run(&mut h, "404", 900.0, |h| {
        if !released && in_phase(h, RidePhase::Boarding) {
            let d = decks(h)[0];
            let lift = lift_of(h, d);
            if half_in && past_the_door_m(h, lift) < 0.35 {
                return;
            }
            let f = format!(
                r#"{{"type":"lift-call-api-v2","requestId":1,"buildingId":"building:storey","groupId":"1","callType":"hold_open","payload":{{"request_id":1,"time":"2026-01-05T08:00:00Z","lift_deck":{d},"served_area":8000,"hard_time":0,"soft_time":0}}}}"#
            );
            h.with_service(|s| s.handle(other, &f)).expect("the service in process");
            h.sim_mut().elevators.cars[lift].dwell_left = 0.0;
            released = true;
        }
    });
    assert!(released, "the hold was released while the robot boarded");
    assert!(matches!(end, TaskState::Arrived { .. }), "{end:?} {:?}", h.transitions);
    assert_eq!((h.rides, collisions(&h)), (1, 0));
    h
}

#[test]
fn a_door_closing_before_the_robot_is_half_in_makes_it_back_out_and_call_again() {
    let h = door_closing(false);
    let why = reasons(&h);
    assert!(why.contains(&Reason::DoorClosing) && why.contains(&Reason::BackedOut), "{why:?}");
    assert!(decks(&h).len() >= 2, "called again");
}

#[test]
fn a_door_closing_once_the_robot_is_half_in_lets_it_ride() {
    let h = door_closing(true);
    let why = reasons(&h);
    assert!(!why.contains(&Reason::DoorClosing), "{why:?}");
    assert_eq!(decks(&h).len(), 1, "one call");
}

#[test]
fn no_car_is_a_typed_failure() {
    let mut config = RobotConfig::default();
    config.elevator.wait_timeout_s = 40.0;
    config.elevator.max_calls = 1000;
    let mut h = harness_with("B", false, config.clone());
    h.start_at("805", 0.0).expect("start");
    for lift in 0..2 {
        h.with_service(|s| s.inject(Fault::OutOfService { lift })).expect("the service in process");
    }
    let end = run(&mut h, "404", 600.0, |_| {});
    let TaskState::Blocked { reason: BlockReason::Elevator(ElevatorFailure::NoCar { waited_s }), .. } = end else {
        panic!("{end:?}")
    };
    assert!((40.0..41.0).contains(&waited_s), "{waited_s}");
    // Too many calls comes first when calls are few.
    config.elevator.max_calls = 2;
    let mut h = harness_with("B", false, config);
    h.start_at("805", 0.0).expect("start");
    for lift in 0..2 {
        h.with_service(|s| s.inject(Fault::OutOfService { lift })).expect("the service in process");
    }
    let end = run(&mut h, "404", 600.0, |_| {});
    assert!(
        matches!(end, TaskState::Blocked { reason: BlockReason::Elevator(ElevatorFailure::TooManyCalls(2)), .. }),
        "{end:?}"
    );
    assert_eq!(h.rides, 0);
}

/// A person holds the door of the car the robot stands in (the bank's DoorHeld fault)
/// until the robot gives up waiting for it to close, and steps away as the robot starts
/// backing out: the robot holds the doors itself (over the API) while its base is in the
/// doorway, so the door sensor is not what keeps them off it.
#[test]
fn backing_out_of_a_car_the_robot_holds_the_doors_itself() {
    let mut config = RobotConfig::default();
    config.elevator.aboard_timeout_s = 10.0;
    let mut h = harness_with("B", false, config);
    h.start_at("805", 0.0).expect("start");
    let (mut person, mut gone, mut in_doorway, mut held) = (false, false, 0, 0);
    let end = run(&mut h, "404", 900.0, |h| {
        let Some(&d) = decks(h).first() else { return };
        let lift = lift_of(h, d);
        if !person && in_phase(h, RidePhase::Aboard) {
            h.with_service(|s| s.inject(Fault::DoorHeld { lift, seconds: 60.0 })).expect("the service in process");
            person = true;
        }
        if !in_phase(h, RidePhase::Backing) {
            return;
        }
        if !gone {
            h.with_service(|s| s.inject(Fault::DoorHeld { lift, seconds: 0.0 })).expect("the service in process");
            gone = true;
        }
        let sim = h.sim();
        let (Some(r), door) = (sim.robot.as_ref(), sim.world.cars[lift].door(7)) else { return };
        let normal = (r.pose[0] - door.center[0]) * door.out[0] + (r.pose[1] - door.center[1]) * door.out[1];
        if normal.abs() < r.limits.radius {
            in_doorway += 1;
            held += usize::from(sim.elevators.cars[lift].hold);
        }
    });
    assert!(matches!(end, TaskState::Arrived { .. }), "{end:?} {:?}", h.transitions);
    assert!(reasons(&h).contains(&Reason::DoorHeldOpen), "{:?}", reasons(&h));
    assert_eq!((h.rides, collisions(&h)), (1, 0));
    // The first step's request reaches the bank at the step's end.
    assert!(in_doorway >= 3 && held + 1 >= in_doorway, "held {held} of {in_doorway} steps in the doorway");
}

/// A person holds the door of the car the robot stands in (the bank's DoorHeld fault, 60 s):
/// aboard with the door open for `elevator.aboard_timeout_s` (30 s), the robot backs out to
/// the hall, calls again and rides.
#[test]
fn a_door_held_open_with_the_robot_aboard_makes_it_back_out_and_call_again() {
    let mut h = harness("B", false);
    h.start_at("805", 0.0).expect("start");
    let mut held = None;
    let end = run(&mut h, "404", 900.0, |h| {
        if held.is_none()
            && in_phase(h, RidePhase::Aboard)
            && let Some(&d) = decks(h).first()
        {
            let lift = lift_of(h, d);
            h.with_service(|s| s.inject(Fault::DoorHeld { lift, seconds: 60.0 })).expect("the service in process");
            held = Some(h.sim().time);
        }
    });
    assert!(held.is_some(), "the robot was aboard");
    assert!(matches!(end, TaskState::Arrived { .. }), "{end:?}");
    let t = when(&h, Reason::DoorHeldOpen).expect("backed out of the held car");
    let aboard_s = t - held.unwrap_or(t);
    assert!((25.0..35.0).contains(&aboard_s), "backed out {aboard_s:.1} s after the hold");
    let after: Vec<Reason> = reasons(&h).into_iter().skip_while(|r| *r != Reason::DoorHeldOpen).collect();
    assert!(after.contains(&Reason::BackedOut) && after.contains(&Reason::DoorsClosed), "{after:?}");
    assert_eq!((h.rides, collisions(&h)), (1, 0));
}

/// Aboard with the door closed longer than `elevator.ride_timeout_s` (set to 3 s, less than
/// the ride from 8 to 4 takes): a typed failure with the time aboard, the robot in the car.
#[test]
fn a_ride_that_takes_too_long_is_a_typed_failure() {
    let mut config = RobotConfig::default();
    config.elevator.ride_timeout_s = 3.0;
    let mut h = harness_with("B", false, config);
    h.start_at("805", 0.0).expect("start");
    let end = run(&mut h, "404", 600.0, |_| {});
    let TaskState::Blocked { reason: BlockReason::Elevator(ElevatorFailure::RideTimeout { riding_s }), .. } = end
    else {
        panic!("{end:?}")
    };
    assert!((3.0..3.5).contains(&riding_s), "{riding_s}");
    assert_eq!(collisions(&h), 0);
}

/// A person stands still on the exit's way at floor 4 (on the car's hall node, 0.6 m
/// before the door) with `elevator.exit_timeout_s` at 20 s: the robot, backing out, stops
/// short of them (no contact), and after 20 s lets the car's doors go (the car is not held
/// from everyone else) and reports the typed failure with the time it waited.
#[test]
fn an_exit_blocked_for_good_lets_the_doors_go_and_is_a_typed_failure() {
    let mut config = RobotConfig::default();
    config.elevator.exit_timeout_s = 20.0;
    let mut h = harness_with("B", false, config);
    h.start_at("805", 0.0).expect("start");
    let mut lift = None;
    let end = run(&mut h, "404", 900.0, |h| {
        if lift.is_none() && in_phase(h, RidePhase::Riding) {
            let l = lift_of(h, decks(h)[0]);
            let at = {
                let sim = h.sim();
                let door = sim.world.cars[l].door(3);
                [door.center[0] + 0.6 * door.out[0], door.center[1] + 0.6 * door.out[1]]
            };
            h.sim_mut().add_person(3, at);
            lift = Some(l);
        }
    });
    let lift = lift.expect("the robot rode");
    let TaskState::Blocked { reason: BlockReason::Elevator(ElevatorFailure::ExitBlocked { waited_s }), .. } = end
    else {
        panic!("{end:?} {:?}", h.transitions)
    };
    assert!((20.0..20.5).contains(&waited_s), "{waited_s}");
    assert_eq!(collisions(&h), 0);
    assert!(past_the_door_m(&h, lift) > -0.1, "still in the car's doorway or in it");
    // The release reaches the bank at the next step: the car's doors are no longer held.
    for _ in 0..3 {
        h.cycle().expect("cycle");
    }
    assert!(!h.sim().elevators.cars[lift].hold, "the doors are let go");
}

/// Seconds spent in each elevator phase over the whole run, summed (phase, seconds).
fn phase_times(h: &Harness) -> Vec<(RidePhase, f64)> {
    let mut out: Vec<(RidePhase, f64)> = Vec::new();
    let mut current: Option<(RidePhase, f64)> = None;
    for (t, e) in &h.transitions {
        if let RobotEvent::Transition { to, .. } = e {
            if let Some((p, since)) = current.take() {
                match out.iter_mut().find(|(q, _)| *q == p) {
                    Some(x) => x.1 += t - since,
                    None => out.push((p, t - since)),
                }
            }
            if let StateKind::Elevator(p) = to {
                current = Some((*p, *t));
            }
        }
    }
    out
}

/// Per ride: (floors, seconds from the hall reached to driving on at the target floor).
fn ride_times(h: &Harness) -> Vec<f64> {
    let mut out = Vec::new();
    let mut start = None;
    for (t, e) in &h.transitions {
        match e {
            RobotEvent::Transition { reason: Reason::ElevatorReached, .. } => start = Some(*t),
            RobotEvent::Transition { reason: Reason::Carried, .. } => {
                if let Some(s) = start.take() {
                    out.push(t - s);
                }
            }
            _ => {}
        }
    }
    out
}

#[test]
fn twenty_seeded_rides_with_people_all_succeed() {
    let mut h = harness("B", true);
    h.start_at("809", 0.0).expect("start");
    let model = h.robot.config().planner.elevator;
    let fixed = model.expected_wait_s + model.doors_s + model.boarding_s;
    let elevations: Vec<f64> = h.sim().world.spec.floors.iter().map(|f| f.elevation_m).collect();
    let mut rng = 0x5EEDu64;
    let mut floor = 7usize;
    let mut overheads = Vec::new();
    for ride in 0..20 {
        // The next floor (2-8, not this one), drawn from a fixed seed.
        rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let next = 1 + ((rng >> 33) as usize % 6 + floor) % 7;
        let next = if next == floor { 1 + (next % 7) } else { next };
        let goal = format!("{}09", next + 1);
        let (before, t0) = (ride_times(&h).len(), h.sim().time);
        let end = run(&mut h, &goal, 900.0, |_| {});
        assert!(
            matches!(end, TaskState::Arrived { .. }),
            "ride {ride} to {goal}: {end:?} {:?}",
            h.transitions.iter().filter(|(t, _)| *t >= t0).collect::<Vec<_>>()
        );
        let times = ride_times(&h);
        assert_eq!(times.len(), before + 1, "ride {ride}: one ride to {goal}");
        let height = elevations[next] - elevations[floor];
        let travel = model.time_s(height) / model.weight - fixed;
        overheads.push(times[before] - travel);
        eprintln!(
            "ride {ride}: {} -> {}: {:.1} s ({:.1} s overhead), trip {:.1} s",
            floor + 1,
            next + 1,
            times[before],
            times[before] - travel,
            h.sim().time - t0
        );
        floor = next;
    }
    let contacts = h.sim().robot.as_ref().map(|r| r.contacts.clone()).unwrap_or_default();
    assert_eq!((h.rides, collisions(&h)), (20, 0), "{contacts:?}");
    let n = overheads.len() as f64;
    let mean = overheads.iter().sum::<f64>() / n;
    let worst = overheads.iter().cloned().fold(0.0, f64::max);
    let sd = (overheads.iter().map(|o| (o - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let stderr = sd / n.sqrt();
    eprintln!(
        "ride overhead (wait + board + doors + exit) over 20 rides: mean {mean:.1} s (standard error {stderr:.1} s), worst {worst:.1} s; the planner's model: {fixed:.1} s"
    );
    let per_ride: Vec<String> =
        phase_times(&h).iter().map(|(p, t)| format!("{p:?} {:.1} s", t / overheads.len() as f64)).collect();
    eprintln!("per ride: {}", per_ride.join(", "));
    // The model's defaults come from this measurement: within 2.5 standard errors of its
    // mean. The waits and the stops on the way are the simulated people's traffic, which
    // any change in when the robot reaches a hall reshuffles: with the robot's boarding and
    // exit unchanged (4.5-4.6 s and 5.8-5.9 s a ride) the mean has measured 49.2 s and 66.6 s
    // (standard error 9.0 s), so a fixed share of it (a quarter, before) failed on traffic.
    let s = stats(h.samples.iter());
    assert!(
        (mean - fixed).abs() <= 2.5 * stderr,
        "the model's {fixed:.1} s against the measured {mean:.1} s ± {stderr:.1} s"
    );
    assert!(s.mean_m <= 0.05, "mean {:.3} m", s.mean_m);
}

/// [`around_a_bank_out_of_service`] over real sockets: one link whose token covers both
/// banks, each request in its bank's group, the first bank's subscription cut short when
/// the robot turns to the second.
#[test]
fn a_bank_out_of_service_is_driven_round_over_real_sockets() {
    let mut sim = Sim::new(BuildingSpec::resolve(common::TWO_BANKS).expect("two banks"));
    sim.people.clear();
    let options = HarnessOptions { lidar: LidarModel::os1_64(512), ..HarnessOptions::default() };
    let h = Harness::over_socket(sim, common::surveyed(common::TWO_BANKS), options).expect("harness over a socket");
    around_a_bank_out_of_service(h);
}

#[test]
fn the_same_ride_over_real_sockets_against_the_elevator_server() {
    // The robot's socket client on one end of a loopback socket, the elevator server (the
    // one `storey elevator serve` runs) serving this simulator's cars on the other.
    let mut sim = Sim::new(BuildingSpec::builtin("B").expect("built-in"));
    sim.people.clear();
    let options = HarnessOptions { lidar: LidarModel::os1_64(512), ..HarnessOptions::default() };
    let mut h = Harness::over_socket(sim, common::surveyed("B"), options).expect("harness over a socket");
    h.start_at("805", 0.0).expect("start");
    h.go_to("404").expect("404");
    assert!(h.elevator_log.iter().any(|(_, e)| matches!(e, Event::Connected { .. })), "connected over the socket");
    assert_one_ride_to_floor_4(&h);
}

/// The same ride against `storey elevator serve --remote-cars` in its own process: the
/// robot's socket client rides through that server, and this simulator's cars are the
/// server's bank over the bridge (`/sim/bank`). The car's events reach the robot from the
/// other process in order, and it arrives localized.
#[test]
fn the_same_ride_against_storey_elevator_serve_in_another_process() {
    let (_server, url, text) = common::serve(&["--building", "B", "--remote-cars"]);
    assert!(text.contains("(cars driven by a simulator over /sim/bank)"), "{text}");
    let mut sim = Sim::new(BuildingSpec::builtin("B").expect("built-in"));
    sim.people.clear();
    let options = HarnessOptions { lidar: LidarModel::os1_64(512), ..HarnessOptions::default() };
    let mut h =
        Harness::over_remote(sim, common::surveyed("B"), options, &url, "storey", "s3").expect("over the bridge");
    // The service is in the other process: the harness says so instead of reaching it.
    let err = h.with_service(|s| s.active_calls()).expect_err("no service in process");
    assert!(err.to_string().contains("another process"), "{err}");
    // A second simulator may not drive the same cars, and the first keeps them.
    let layout = storey_elevator::Bank::layout(&*h.sim());
    let second = BankLink::connect(&url, "storey", "s3", &layout, Duration::from_secs(5)).err().expect("refused");
    assert!(second.to_string().contains("409"), "{second}");
    h.start_at("805", 0.0).expect("start");
    h.go_to("404").expect("404");
    assert!(h.elevator_log.iter().any(|(_, e)| matches!(e, Event::Connected { .. })), "connected to the server");
    assert_one_ride_to_floor_4(&h);
    assert_the_cars_events_and_the_arrival(&mut h);
}

/// The bridge refuses, with the reason, a wrong secret and a building that is not the
/// server's; the server goes on serving (a right one connects after).
#[test]
fn the_bridge_refuses_a_wrong_secret_and_another_building() {
    let (_server, url, _) = common::serve(&["--building", "B", "--remote-cars"]);
    let b = storey_elevator::Bank::layout(&Sim::new(BuildingSpec::builtin("B").expect("B")));
    let a = storey_elevator::Bank::layout(&Sim::new(BuildingSpec::builtin("A").expect("A")));
    let t = Duration::from_secs(5);
    let e = BankLink::connect(&url, "storey", "wrong", &b, t).err().expect("a wrong secret");
    assert!(e.to_string().contains("401"), "{e}");
    let e = BankLink::connect(&url, "storey", "s3", &a, t).err().expect("building A's cars");
    assert!(e.to_string().contains("not the simulator's"), "{e}");
    let e = BankLink::connect("ws://127.0.0.1:1", "storey", "s3", &b, t).err().expect("not http");
    assert!(e.to_string().contains("url"), "{e}");
    let mut ok = BankLink::connect(&url, "storey", "s3", &b, t).expect("building B's cars");
    let mut sim = Sim::new(BuildingSpec::builtin("B").expect("B"));
    sim.people.clear();
    let mut state = storey_elevator::bridge::state_of(&sim, &b);
    assert!(ok.exchange(state.clone()).expect("a state").is_empty(), "no calls, no commands");
    // A state that breaks the layout is refused with its field, and the bridge closed.
    state.cars.pop();
    let e = ok.exchange(state).expect_err("one car short");
    assert!(e.to_string().contains("state.cars"), "{e}");
}
