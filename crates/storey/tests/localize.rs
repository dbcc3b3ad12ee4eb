//! Localization on simulated drives in the built-in buildings (each surveyed once here):
//! accuracy with people walking and floor switches on look-alike floors in the default
//! building B; the mirror-walled car, kidnapping and unusable scans in the small building A.
//! Truth comes from the simulator.

use storey::harness::{Harness, HarnessOptions, stats};
use storey_localize::{Event, Rejection};
use storey_map::{Bundle, FloorId, StackOptions};
use storey_sim::{BuildingSpec, LidarModel, Sim};

mod common;

/// A drive in built-in building `name` (people walking or not) with the test's lidar
/// (OS1-64 at 512 columns, at its `mount_x`/`mount_y`) and `options` otherwise.
fn drive_with(name: &str, people: bool, options: HarnessOptions) -> Harness {
    let map = common::surveyed(name);
    let mut sim = Sim::new(BuildingSpec::builtin(name).expect("built-in"));
    if !people {
        sim.people.clear();
    }
    let lidar =
        LidarModel { mount_x: options.lidar.mount_x, mount_y: options.lidar.mount_y, ..LidarModel::os1_64(512) };
    Harness::new(sim, map, HarnessOptions { lidar, ..options }).expect("drive")
}

fn drive_in(name: &str, people: bool) -> Harness {
    drive_with(name, people, HarnessOptions::default())
}

fn drive(people: bool) -> Harness {
    drive_in("A", people)
}

#[test]
fn an_ordinary_drive_with_people_in_building_b_is_accurate() {
    let mut d = drive_in("B", true);
    d.start_at("305", 0.0).expect("start");
    d.go_to("313").expect("313");
    d.go_to("309").expect("309");
    let s = stats(d.samples.iter());
    eprintln!("{s:?}");
    assert!(s.scans > 200);
    assert!(s.mean_m <= 0.05, "mean {:.3} m", s.mean_m);
    assert!(s.max_m <= 0.25, "max {:.3} m", s.max_m);
    assert!(s.yaw_mean_deg <= 0.5, "yaw {:.3}°", s.yaw_mean_deg);
    assert_eq!(s.lost_scans, 0, "lost on an ordinary drive");
    // Driving, one sweep in two is registered (task.drive_register_s, 0.2 s); the others
    // are declined, and the harness does not cast them.
    let registered = d.samples.iter().filter(|s| s.times.registration > 0.0).count();
    eprintln!("{registered} of {} steps registered, {} sweeps cast", d.samples.len(), d.sweeps);
    assert!(registered <= d.sweeps && d.sweeps * 10 <= d.samples.len() * 6, "{} sweeps cast", d.sweeps);
    assert!(registered * 10 >= d.samples.len() * 4, "{registered} registered");
}

#[test]
fn after_a_floor_switch_the_robot_localizes_on_the_new_floor() {
    // Floors 2-7 of B share one layout (look-alike floors): only the current floor's map is used.
    let mut d = drive_in("B", false);
    d.start_at("402", 0.0).expect("start");
    d.go_to("603").expect("to floor 6");
    d.go_to("202").expect("to floor 2");
    assert_eq!(d.rides, 2);
    for k in [5usize, 1] {
        let on: Vec<_> = d.samples.iter().filter(|s| s.floor == k).collect();
        assert!(on.len() > 50, "floor {k}: {} scans", on.len());
        let s = stats(on.iter().copied());
        assert!(s.max_m <= 0.25 && s.mean_m <= 0.05, "floor {k}: {s:?}");
    }
    assert_eq!(d.robot.floor(), Some(FloorId(1)));
    assert_eq!(d.sim().robot.as_ref().map(|r| r.floor), Some(1));
}

#[test]
fn inside_the_mirror_car_registration_is_flagged_not_trusted() {
    let mut d = drive(false);
    d.start_at("101", 0.0).expect("start");
    // Into car L1 (interior [3.4, 2.5, 5.4, 4.5] on floor 1) with its doors shut: only the
    // car's mirror walls and their reflections are in view.
    let (cx, cy) = (4.4, 3.5);
    d.sim_mut().teleport_robot(0, [cx, cy, 0.3]).expect("into the car");
    let (_, truth) = d.truth_in_map().expect("truth");
    let now = d.sim().time;
    d.robot.set_pose(FloorId(0), truth, now).expect("floor");
    let mut low = 0;
    for _ in 0..20 {
        let s = d.cycle().expect("cycle").expect("localized").clone();
        if !s.high_confidence {
            low += 1;
        } else {
            assert!(s.err_m < 0.1, "a confident estimate {:.3} m off", s.err_m);
        }
    }
    assert!(low >= 15, "only {low} of 20 scans in the car were flagged low-confidence");
}

#[test]
fn a_kidnapped_robot_is_declared_lost_and_recovers() {
    let mut d = drive(false);
    d.start_at("101", 0.0).expect("start");
    for _ in 0..5 {
        d.cycle().expect("settle");
    }
    // Carried 3 m along the corridor without the localizer knowing.
    let p = d.sim().robot.as_ref().expect("robot").pose;
    d.sim_mut().teleport_robot(0, [p[0] + 3.0, p[1], p[2]]).expect("kidnapped");
    let t0 = d.sim().time;
    let (mut lost_at, mut found_at) = (None, None);
    let mut fell = 0;
    for _ in 0..150 {
        let s = d.cycle().expect("cycle").expect("localized").clone();
        fell += s.events.iter().filter(|e| matches!(e, Event::Rejected(Rejection::OverlapFell { .. }))).count();
        if lost_at.is_none() && s.events.contains(&Event::Lost) {
            lost_at = Some(d.sim().time - t0);
        }
        if lost_at.is_some() && s.events.contains(&Event::Recovered) {
            found_at = Some(d.sim().time - t0);
        }
        if found_at.is_some() {
            break;
        }
    }
    let lost_at = lost_at.expect("never declared lost");
    // The wrong pose still overlaps the corridor's walls; what rejects it is the fall.
    assert!(fell > 0, "no rejection said the overlap fell");
    assert!(lost_at <= 2.0, "declared lost after {lost_at:.1} s");
    let found_at = found_at.expect("never recovered");
    assert!(found_at <= 10.0, "recovered after {found_at:.1} s");
    let s = d.cycle().expect("cycle").expect("localized");
    assert!(s.err_m < 0.1, "after recovery {:.3} m off", s.err_m);
}

#[test]
fn gicp_instead_of_vgicp_localizes_as_well() {
    let localizer = storey_localize::LocalizerOptions {
        method: storey_localize::MapMethod::Gicp,
        ..storey_localize::LocalizerOptions::default()
    };
    let robot = storey_task::RobotConfig { localizer, ..storey_task::RobotConfig::default() };
    let mut d = drive_with("A", false, HarnessOptions { robot, ..HarnessOptions::default() });
    d.start_at("101", 0.0).expect("start");
    d.go_to("107").expect("107");
    let s = stats(d.samples.iter());
    assert!(s.scans > 50 && s.mean_m <= 0.05 && s.max_m <= 0.25 && s.lost_scans == 0, "{s:?}");
}

/// Stacking building B's floors on their stairwell (eq. 1) recovers the simulator's true
/// floor frames relative to the first floor: within 5 cm and 0.3° (a thinned NDT source on
/// the coarse layers leaves a floor 0.4-2 m and 1-11° off).
#[test]
fn stacking_building_b_recovers_the_true_floor_frames() {
    let dir = common::surveyed("B");
    let stacks = Bundle::load(dir).expect("bundle").build(&StackOptions::default(), 0.2).expect("stack");
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).expect("truth")).expect("json");
    let iso = |m: &serde_json::Value| {
        storey_cloud::pose::from_rows(&serde_json::from_value::<[[f64; 4]; 4]>(m.clone()).expect("a 4x4"))
    };
    let floors = truth["floors"].as_array().expect("floors");
    assert_eq!(floors.len(), stacks.len());
    let (t0, s0) = (iso(&floors[0]["T_B_M"]), stacks[0].t_b_m);
    for (s, t) in stacks.iter().zip(floors) {
        assert_eq!(t["name"].as_str(), Some(s.name.as_str()));
        let d = (t0.inverse() * iso(&t["T_B_M"])).inverse() * (s0.inverse() * s.t_b_m);
        let (et, er) = (d.translation.vector.norm(), d.rotation.angle().to_degrees());
        eprintln!("floor {}: {et:.4} m {er:.3}° from the truth, score {:.3}", s.name, s.score);
        assert!(et < 0.05 && er < 0.3, "floor {}: {et:.4} m {er:.3}°", s.name);
    }
}

/// LiDAR alone (no wheel odometry, no gyro): a robot that drives and then stops keeps its
/// pose. The constant-velocity prediction is wrong when it stops; odometry on deskewed
/// scans then measured steps alternating about ±0.1 m that grew until the robot was lost
/// (odometry registers the scans as swept, so the error is not fed back).
#[test]
fn lidar_only_a_robot_that_stops_keeps_its_pose() {
    let mut d =
        drive_with("A", false, HarnessOptions { wheel_odometry: false, use_imu: false, ..HarnessOptions::default() });
    d.start_at("101", 0.0).expect("start");
    for _ in 0..20 {
        d.cycle_with(Some((0.8, 0.0))).expect("drive");
    }
    let moved = d.samples.len();
    for _ in 0..40 {
        d.cycle_with(Some((0.0, 0.0))).expect("stand");
    }
    let still = &d.samples[moved..];
    let s = stats(still.iter());
    eprintln!("{s:?}");
    assert!(still.iter().all(|s| s.accepted), "rejected scans while standing");
    assert_eq!(s.lost_scans, 0);
    assert!(s.max_m <= 0.05, "standing still, the estimate is {:.3} m off", s.max_m);
    // How far the estimate moves between scans beyond the true motion, once at rest (the
    // first two scans still see the robot brake).
    let off = |s: &storey::harness::Sample| [s.estimate[0] - s.truth[0], s.estimate[1] - s.truth[1]];
    let jitter = still[2..].windows(2).map(|w| {
        let (a, b) = (off(&w[0]), off(&w[1]));
        (b[0] - a[0]).hypot(b[1] - a[1])
    });
    let jitter = jitter.fold(0.0f64, f64::max);
    eprintln!("jitter {jitter:.4} m");
    assert!(jitter <= 0.03, "standing still, the estimate jumps {jitter:.3} m between scans");
}

/// Building B's 3rd-floor corridor with one person walking it the other way: the robot
/// and the person each head for the other's start. Returns the robot's contacts with
/// people (the simulator's record) after it arrives. The person keeps `personal_space_m`
/// from the robot's body (the spec's default is 0.15 m; 0 is someone who walks straight
/// on and leaves the passing to the robot).
fn head_on(from: &str, to: &str, options: HarnessOptions, personal_space_m: f64) -> usize {
    let mut d = drive_with("B", false, options);
    d.sim_mut().world.spec.people.personal_space_m = personal_space_m;
    let n = d.sim().planner.find(to).expect("node");
    let node = d.sim().graph.nodes[n].clone();
    let (floor, at) = (node.floor.0 as usize, node.position);
    let person = d.sim_mut().add_person(floor, at);
    d.start_at(from, 0.0).expect("start");
    d.sim_mut().send_person(person, from).expect("route for the person");
    d.go_to(to).expect("arrives");
    d.sim().robot.as_ref().expect("robot").contacts.iter().filter(|c| c.person).count()
}

/// The follower slows to `slow_mps` where its front laser sees something near the way
/// ahead (Nav2's collision-monitor slowdown zone): it passes a person coming down the
/// corridor without touching them, both ways, even one who keeps no distance from it.
/// Without the slowdown (`slow_mps` at cruise speed) the same scenes with that person end
/// in contact (3 in the two when this was written): the scene is one the follower has to
/// handle. (People who keep their 0.15 m give way enough that the control scene touches
/// nobody, so the control is run with the ones who do not.)
#[test]
fn the_follower_passes_people_coming_the_other_way() {
    const SCENES: [(&str, &str); 2] = [("305", "313"), ("313", "305")];
    let mut pursuit = HarnessOptions::default();
    pursuit.robot.controller = storey_task::ControllerKind::PurePursuit;
    for (from, to) in SCENES {
        for space in [0.15, 0.0] {
            let touched = head_on(from, to, pursuit.clone(), space);
            assert_eq!(touched, 0, "{from} -> {to}, personal space {space} m: touched the person");
        }
    }
    let mut fast = pursuit;
    fast.robot.follower.slow_mps = fast.robot.follower.cruise_mps;
    let touched: usize = SCENES.iter().map(|(f, t)| head_on(f, t, fast.clone(), 0.0)).sum();
    assert!(touched > 0, "without the slowdown nobody was touched: the scene no longer tests it");
}

/// The same scenes with the timed elastic band (`controller = "teb"`): the person is
/// tracked from the lasers and passed without contact.
#[test]
fn the_band_passes_people_coming_the_other_way() {
    let mut teb = HarnessOptions::default();
    teb.robot.controller = storey_task::ControllerKind::Teb;
    for (from, to) in [("305", "313"), ("313", "305")] {
        assert_eq!(head_on(from, to, teb.clone(), 0.15), 0, "{from} -> {to}: touched the person");
    }
}

/// A robot whose LiDAR sits 0.3 m ahead of the axle (the simulator casts from there, the
/// robot's config says so): it localizes its base and steers within the same bounds.
#[test]
fn a_lidar_ahead_of_the_axle_localizes_and_steers_within_the_bounds() {
    let mut options = HarnessOptions::default();
    options.lidar.mount_x = 0.3;
    let mut d = drive_with("B", true, options);
    assert_eq!(d.options.robot.lidar.x_m, 0.3);
    d.start_at("305", 0.0).expect("start");
    d.go_to("313").expect("313");
    let s = stats(d.samples.iter());
    eprintln!("{s:?}");
    // 305 -> 313 is about 10 m: at least 6 s of driving, 60 sweeps at 10 Hz.
    assert!(s.scans >= 60 && s.lost_scans == 0, "{s:?}");
    assert!(s.mean_m <= 0.05 && s.max_m <= 0.25 && s.yaw_mean_deg <= 0.5, "{s:?}");
}

/// The robot steers by its estimate propagated to the step's time (wheel odometry since
/// the sweep's start), not by the pose at the start of a 0.1 s old sweep: driving at 1 m/s
/// the propagated pose is within 5 cm of the truth at that time, where the sweep's pose
/// is 10 cm behind it; and where the robot stops, its pose is within 5 cm of the truth.
#[test]
fn steering_uses_the_pose_propagated_to_now() {
    let mut d = drive(false);
    d.start_at("101", 0.0).expect("start");
    d.go_to("107").expect("107");
    let mut at_speed = 0;
    for w in d.samples.windows(2) {
        let moved = (w[1].truth[0] - w[0].truth[0]).hypot(w[1].truth[1] - w[0].truth[1]);
        if moved < 0.095 {
            continue;
        }
        at_speed += 1;
        // The step after sweep 0 is at sweep 1's start: the sweep's own estimate is about a
        // sweep's travel behind the truth then.
        let stale = (w[0].estimate[0] - w[1].truth[0]).hypot(w[0].estimate[1] - w[1].truth[1]);
        assert!(w[0].now_err_m <= 0.05, "at {:.1} s: the pose now is {:.3} m off", w[0].time, w[0].now_err_m);
        assert!(stale > 0.08, "the stale pose would be as good: {stale:.3}");
    }
    assert!(at_speed >= 50, "only {at_speed} sweeps at 1 m/s");
    // Stand until the base is at rest: the stop is where the estimate says.
    for _ in 0..10 {
        d.cycle().expect("stand");
    }
    let p = d.last_output().and_then(|o| o.diagnostics.pose).expect("pose");
    let (_, truth) = d.truth_in_map().expect("truth");
    let off = (p.pose[0] - truth[0]).hypot(p.pose[1] - truth[1]);
    assert!(off <= 0.05, "stopped {off:.3} m from where the robot believes");
    assert!(d.sim().robot.as_ref().is_some_and(|r| r.v.abs() < 1e-3), "still moving");
}

/// The same day is the same to the bit on one thread and on two, and run twice: a drive
/// in building A with an elevator ride, every estimate and every contact compared.
#[test]
fn a_drive_is_the_same_on_one_and_two_threads() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        pool.install(|| {
            let mut d = drive(true);
            d.start_at("102", 0.0).expect("start");
            d.go_to("205").expect("205");
            assert_eq!(d.rides, 1);
            let est: Vec<[u64; 3]> = d.samples.iter().map(|s| s.estimate.map(f64::to_bits)).collect();
            let contacts = d.sim().robot.as_ref().map(|r| format!("{:?}", r.contacts)).unwrap_or_default();
            (est, contacts, d.sim().time.to_bits(), format!("{:?}", d.transitions))
        })
    };
    let one = run(1);
    let two = run(2);
    assert!(one.0.len() > 100, "{} sweeps", one.0.len());
    assert!(one == two, "one and two threads differ");
    assert!(two == run(2), "two runs on two threads differ");
}
