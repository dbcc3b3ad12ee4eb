//! Docking at building B's rooftop station by its AprilTag markers (seed paper IV.D.4,
//! Table 1, Algorithm 2; issue 23): the robot's cameras render the station's real
//! tag36h11 bitmaps in the dark station, the robot finds them, drives in by them without
//! map registration, turns, is loaded by the simulated manipulator, and leaves until its
//! rear camera sees the outside marker. Truth (the dock pose, contacts) is the
//! simulator's.

use storey::harness::{Harness, HarnessOptions};
use storey_sim::{BuildingSpec, LidarModel, Sim};
use storey_task::{BlockReason, DockFailure, DockPhase, Reason, RobotConfig, RobotEvent, StateKind, TaskState};

mod common;

fn harness() -> Harness {
    let map = common::surveyed("B");
    let mut sim = Sim::new(BuildingSpec::builtin("B").expect("built-in"));
    sim.people.clear();
    let options =
        HarnessOptions { lidar: LidarModel::os1_64(512), robot: RobotConfig::default(), ..HarnessOptions::default() };
    Harness::new(sim, map, options).expect("harness")
}

/// The docking phases the robot went through, in order (repeats folded).
fn phases(h: &Harness) -> Vec<DockPhase> {
    let mut out: Vec<DockPhase> = Vec::new();
    for (_, e) in &h.transitions {
        if let RobotEvent::Transition { to: StateKind::Docking(p), .. } = e
            && out.last() != Some(p)
        {
            out.push(*p);
        }
    }
    out
}

/// When the robot first changed state for `reason` (simulation s).
fn when(h: &Harness, reason: Reason) -> Option<f64> {
    h.transitions
        .iter()
        .find(|(_, e)| matches!(e, RobotEvent::Transition { reason: r, .. } if *r == reason))
        .map(|x| x.0)
}

/// The true base pose against the station's docking pose turned 180° for loading
/// (position m, yaw degrees).
fn dock_error(h: &Harness) -> (f64, f64) {
    let sim = h.sim();
    let d = sim.world.dock.as_ref().expect("a dock");
    let r = sim.robot.as_ref().expect("robot").pose;
    let e = r[2] - d.pose[2] - std::f64::consts::PI;
    ((r[0] - d.pose[0]).hypot(r[1] - d.pose[1]), e.sin().atan2(e.cos()).to_degrees().abs())
}

/// The last sweep registered against the map (the robot declines sweeps between
/// registrations while driving and standing by: those are dead-reckoned, not accepted),
/// checked to be of the last second.
fn last_registered(h: &Harness) -> &storey::harness::Sample {
    let last = h.samples.iter().rev().find(|s| s.times.registration > 0.0).expect("a registered sweep");
    let end = h.samples.last().expect("samples").time;
    assert!(end - last.time <= 1.0, "no sweep registered since {:.1} s (end {end:.1} s)", last.time);
    last
}

fn collisions(h: &Harness) -> usize {
    h.sim().robot.as_ref().map_or(usize::MAX, |r| r.collisions)
}

fn in_phase(h: &Harness, phase: DockPhase) -> bool {
    matches!(h.robot.state(), TaskState::Docking { phase: p, .. } if *p == phase)
}

const DOCKED: [DockPhase; 6] = [
    DockPhase::Searching,
    DockPhase::ApproachFar,
    DockPhase::ApproachNear,
    DockPhase::Stopping,
    DockPhase::Turning,
    DockPhase::Loading,
];

#[test]
fn the_robot_docks_by_the_markers_is_loaded_leaves_and_drives_on() {
    let mut h = harness();
    h.start_at("808", -90.0_f64.to_radians()).expect("start");
    h.go_to_within("dock", 300.0).unwrap_or_else(|e| panic!("{e:#}: {:?}", h.transitions));
    let (err_m, err_deg) = dock_error(&h);
    eprintln!("docked {err_m:.3} m, {err_deg:.2}° from the dock pose; {} images", h.images);
    assert_eq!(phases(&h), DOCKED, "{:?}", h.transitions);
    // Table 1's state 3 lasts the paper's 3 s.
    let stood = when(&h, Reason::Stood).expect("stood") - when(&h, Reason::DockPointReached).expect("reached");
    assert!((3.0..3.3).contains(&stood), "stood {stood:.2} s");
    assert!(err_m < 0.05 && err_deg < 1.0, "docked {err_m:.3} m, {err_deg:.2}° from the dock pose");
    // Docked, the robot has asked to be loaded; the parcels come, it leaves by itself.
    assert!(h.station.asked);
    h.queue_parcels(3);
    h.run_until(120.0, |s| *s == TaskState::Idle).unwrap_or_else(|e| panic!("{e:#}: {:?}", h.transitions));
    assert_eq!(h.station.loads.len(), 1);
    let mut all = DOCKED.to_vec();
    all.extend([DockPhase::Departing, DockPhase::ToDriving]);
    assert_eq!(phases(&h), all);
    // Out of the station the map registration has taken over again.
    let last = last_registered(&h);
    assert!(last.accepted && last.err_m < 0.1, "after the departure: {last:?}");
    h.go_to_within("805", 300.0).unwrap_or_else(|e| panic!("{e:#}: {:?}", h.transitions));
    assert_eq!(collisions(&h), 0);
}

#[test]
fn a_robot_started_docked_leaves_when_given_a_goal_and_docks_again() {
    let mut h = harness();
    let yaw = h.sim().world.dock.as_ref().expect("dock").pose[2] + std::f64::consts::PI;
    h.start_at("dock", yaw).expect("start");
    h.robot.start_docked().expect("docked");
    assert!(in_phase(&h, DockPhase::Loading));
    // A goal while docked and not loaded: the robot leaves by the markers first.
    h.go_to_within("dock-gate", 120.0).unwrap_or_else(|e| panic!("{e:#}: {:?}", h.transitions));
    assert_eq!(phases(&h), [DockPhase::Loading, DockPhase::Departing, DockPhase::ToDriving]);
    assert!(when(&h, Reason::OutsideMarkerBehind).is_some());
    h.go_to_within("dock", 300.0).unwrap_or_else(|e| panic!("{e:#}: {:?}", h.transitions));
    let (err_m, err_deg) = dock_error(&h);
    assert!(err_m < 0.05 && err_deg < 1.0, "docked {err_m:.3} m, {err_deg:.2}° from the dock pose");
    assert_eq!(collisions(&h), 0);
}

#[test]
fn a_person_in_the_entrance_makes_the_robot_wait() {
    let mut h = harness();
    h.start_at("808", -90.0_f64.to_radians()).expect("start");
    h.robot.go_to("dock").expect("goal");
    let (mut person, mut placed_at, mut waited) = (None, 0.0, 0usize);
    let t0 = h.sim().time;
    while h.sim().time - t0 < 400.0 && !in_phase(&h, DockPhase::Loading) {
        h.cycle().expect("cycle");
        let now = h.sim().time;
        if person.is_none() && in_phase(&h, DockPhase::ApproachFar) {
            // A person stands in the gate.
            let k = h.sim().robot.as_ref().expect("robot").floor;
            person = Some(h.sim_mut().add_person(k, [44.0, 11.0]));
            placed_at = now;
        }
        let blocked = h.last_output().is_some_and(|o| o.diagnostics.events.contains(&RobotEvent::ObstacleAhead));
        waited += usize::from(blocked && person.is_some());
        if let Some(i) = person
            && now - placed_at > 20.0
            && now - placed_at < 20.05
        {
            // ... and steps aside into the station.
            h.sim_mut().people[i].position = [40.0, 15.0];
        }
        assert!(!matches!(h.robot.state(), TaskState::Blocked { .. }), "{:?}", h.robot.state());
    }
    assert!(person.is_some(), "never in state 1: {:?}", h.transitions);
    assert_eq!(phases(&h), DOCKED, "{:?}", h.transitions);
    // It stood for most of the 20 s the person was there.
    assert!(waited as f64 * 0.1 > 12.0, "waited {:.1} s", waited as f64 * 0.1);
    assert_eq!(collisions(&h), 0);
    let (err_m, _) = dock_error(&h);
    assert!(err_m < 0.05, "docked {err_m:.3} m from the dock pose");
}

#[test]
fn a_marker_lost_on_the_approach_makes_the_robot_back_off_and_search() {
    let mut h = harness();
    h.start_at("808", -90.0_f64.to_radians()).expect("start");
    h.robot.go_to("dock").expect("goal");
    let mut covered_at = None;
    let t0 = h.sim().time;
    while h.sim().time - t0 < 400.0 && !in_phase(&h, DockPhase::Loading) {
        h.cycle().expect("cycle");
        let now = h.sim().time;
        if covered_at.is_none() && in_phase(&h, DockPhase::ApproachNear) {
            // A cloth over the inside marker ...
            h.sim_mut().covered_markers.push(1);
            covered_at = Some(now);
        }
        if when(&h, Reason::MarkerLost).is_some_and(|t| now - t > 3.0) {
            // ... taken away again while the robot backs off.
            h.sim_mut().covered_markers.clear();
        }
        assert!(!matches!(h.robot.state(), TaskState::Blocked { .. }), "{:?}", h.robot.state());
    }
    let p = phases(&h);
    let backed = p.iter().position(|x| *x == DockPhase::BackingOff).unwrap_or_else(|| panic!("{:?}", h.transitions));
    assert_eq!(p[..backed], DOCKED[..3], "{p:?}");
    assert_eq!(p.last(), Some(&DockPhase::Loading), "{p:?}");
    assert!(when(&h, Reason::MarkerLost).is_some_and(|t| t > covered_at.unwrap_or(f64::MAX)));
    let (err_m, err_deg) = dock_error(&h);
    assert!(err_m < 0.05 && err_deg < 1.0, "docked {err_m:.3} m, {err_deg:.2}° from the dock pose");
    assert_eq!(collisions(&h), 0);
}

#[test]
fn no_outside_marker_is_a_typed_failure_after_the_searches() {
    let mut h = harness();
    h.sim_mut().covered_markers.push(0);
    h.start_at("dock-gate", 90.0_f64.to_radians()).expect("start");
    let err = h.go_to_within("dock", 120.0).expect_err("no marker to find");
    let searches = RobotConfig::default().dock.max_searches;
    assert!(
        matches!(
            h.robot.state(),
            TaskState::Blocked { reason: BlockReason::Dock(DockFailure::MarkerNotFound { searches: n }), .. } if *n == searches
        ),
        "{err:#}: {:?}",
        h.robot.state()
    );
    assert_eq!(collisions(&h), 0);
}

#[test]
fn a_goal_given_on_the_approach_drops_the_docking_and_drives_there() {
    let mut h = harness();
    h.start_at("dock-gate", -90.0_f64.to_radians()).expect("start");
    h.robot.go_to("dock").expect("goal");
    h.run_until(60.0, |s| matches!(s, TaskState::Docking { phase: DockPhase::ApproachFar, .. }))
        .unwrap_or_else(|e| panic!("{e:#}: {:?}", h.transitions));
    h.go_to_within("808", 120.0).unwrap_or_else(|e| panic!("{e:#}: {:?}", h.transitions));
    // Registration resumed where the docking was dropped.
    let last = last_registered(&h);
    assert!(last.accepted && last.err_m < 0.1, "at 808: {last:?}");
    assert_eq!(collisions(&h), 0);
}
