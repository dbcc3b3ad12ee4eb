//! Ray casting, mirrors, doors, people, cars and the base against hand-computed answers.

use storey_sim::{Activity, BuildingSpec, LaserModel, LidarModel, Sim};

/// A 20 m x 20 m two-floor test building: one car at [8, 8, 10, 10] with its door on the
/// south side (x 8.5..9.5) and mirror walls; a corridor along y = 6.
const TEST: &str = r#"
name = "test"
seed = 5
[[floors]]
name = "1"
elevation_m = 0.0
height_m = 3.0
layout = "box"
[[floors]]
name = "2"
elevation_m = 4.0
height_m = 3.0
layout = "box"
[[layouts]]
name = "box"
corridors = [[[1.0, 6.0], [19.0, 6.0]]]
walls = [{ points = [[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0], [0.0, 0.0]] }]
[[elevators]]
name = "E"
floors = ["1", "2"]
speed_mps = 1.0
accel_mps2 = 0.5
door_open_s = 2.0
door_dwell_s = 3.0
door_close_s = 2.0
mirror = true
cars = [{ name = "E1", rect = [8.0, 8.0, 10.0, 10.0], door = "south", door_width_m = 1.0, start_floor = "1" }]
"#;

fn sim() -> Sim {
    Sim::new(BuildingSpec::parse(TEST, "test").expect("test spec"))
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() < tol
}

#[test]
fn rays_meet_walls_floor_ceiling_and_people_where_geometry_says() {
    let mut s = sim();
    let scene = s.scene(0);
    // East along y = 3: the outer wall at x = 20.
    let h = scene.cast([5.0, 3.0, 1.0], [1.0, 0.0, 0.0], 100.0).expect("wall");
    assert!(close(h.t, 15.0, 1e-9), "{}", h.t);
    // 45° down: the floor plane z = 0 at sqrt(2).
    let d = std::f64::consts::FRAC_1_SQRT_2;
    let h = scene.cast([5.0, 3.0, 1.0], [d, 0.0, -d], 100.0).expect("floor");
    assert!(close(h.t, 2f64.sqrt(), 1e-9) && h.normal == [0.0, 0.0, 1.0]);
    // 30° up: the ceiling z = 3 at 2 / sin 30° = 4.
    let (s30, c30) = (0.5f64, 3f64.sqrt() / 2.0);
    let h = scene.cast([5.0, 3.0, 1.0], [c30, 0.0, s30], 100.0).expect("ceiling");
    assert!(close(h.t, 4.0, 1e-9));
    // Beyond the range: nothing.
    assert!(scene.cast([5.0, 3.0, 1.0], [1.0, 0.0, 0.0], 10.0).is_none());
    // A person (r = 0.25) at (12, 3): the near side at 12 - 0.25 - 5.
    s.add_person(0, [12.0, 3.0]);
    let scene = s.scene(0);
    let h = scene.cast([5.0, 3.0, 1.0], [1.0, 0.0, 0.0], 100.0).expect("person");
    assert!(close(h.t, 6.75, 1e-9), "{}", h.t);
    // Above the person's head (1.7 m): the wall again.
    let h = scene.cast([5.0, 3.0, 2.0], [1.0, 0.0, 0.0], 100.0).expect("wall");
    assert!(close(h.t, 15.0, 1e-9));
    // Floor 2 is its own scene: the floor plane at z = 4.
    let scene = s.scene(1);
    let h = scene.cast([5.0, 3.0, 5.0], [0.0, 0.0, -1.0], 100.0).expect("floor 2");
    assert!(close(h.t, 1.0, 1e-9));
}

#[test]
fn a_mirror_reflects_at_the_angle_of_incidence_and_the_kick_plate_does_not() {
    let s = sim();
    let scene = s.scene(0);
    // From the car centre, 10° off the north wall's normal: reflect at y = 10, cross the
    // car and hit the door wall (plain) at y = 8, x = 9 + 3 tan 10° = 9.53 (beside the
    // 8.5..9.5 door): the whole path 3 / cos 10°, reported as one range.
    let th = 10f64.to_radians();
    let d = [th.sin(), th.cos(), 0.0];
    let (range, mirrored) = scene.trace([9.0, 9.0, 1.0], d, 100.0, 3).expect("return");
    assert!(mirrored);
    assert!(close(range, 3.0 / th.cos(), 1e-9), "{range}");
    // The same ray at 0.2 m (a 2D laser) meets the kick plate: no reflection.
    let (range, mirrored) = scene.trace([9.0, 9.0, 0.2], d, 100.0, 3).expect("return");
    assert!(!mirrored);
    assert!(close(range, 1.0 / th.cos(), 1e-9), "{range}");
}

#[test]
fn a_closed_landing_door_blocks_rays_and_an_open_one_lets_them_into_the_car() {
    let mut s = sim();
    let north = [0.0, 1.0, 0.0];
    let closed = s.scene(0).trace([9.0, 6.0, 1.0], north, 100.0, 0).expect("door");
    assert!(close(closed.0, 2.0, 1e-9), "{:?}", closed);
    let car = s.elevators.hall_call(0, 0).expect("car");
    s.step(2.5);
    assert!(s.elevators.door_on(car, 0) > 0.99, "door {}", s.elevators.door_on(car, 0));
    let open = s.scene(0).cast([9.0, 6.0, 1.0], north, 100.0).expect("car wall");
    assert!(close(open.t, 4.0, 1e-9) && open.mirror, "{:?}", open);
    // Floor 2's landing door stays shut: the car is not there.
    assert!(close(s.scene(1).cast([9.0, 6.0, 5.0], north, 100.0).expect("door").t, 2.0, 1e-9));
}

#[test]
fn a_person_in_the_car_shows_up_in_the_2d_scan() {
    let mut s = sim();
    s.place_robot("1", [9.0, 6.0, std::f64::consts::FRAC_PI_2]).expect("robot");
    s.elevators.hall_call(0, 0);
    s.step(2.5);
    let model = LaserModel::front();
    let ranges_of = |scan: &storey_sim::LaserScan| {
        // The beam along the robot's heading: angle 0 in the scanner frame.
        let i = ((0.0 - scan.angle_min) / scan.angle_increment).round() as usize;
        scan.ranges[i] as f64
    };
    let empty = ranges_of(&s.laser_scan(&model).expect("scan"));
    // Scanner at y = 6.25; the car's back wall (kick plate, not a mirror) at y = 10.
    assert!(close(empty, 3.75, 0.05), "{empty}");
    s.add_person(0, [9.0, 9.0]);
    let with = ranges_of(&s.laser_scan(&model).expect("scan"));
    assert!(close(with, 9.0 - 0.25 - 6.25, 0.05), "{with}");
}

#[test]
fn cars_ride_with_the_spec_kinematics_and_doors_take_their_time() {
    let mut s = sim();
    let car = s.elevators.hall_call(0, 1).expect("assigned");
    // h = 4 m, v = 1, a = 0.5: v²/a = 2 <= h, so t = h/v + v/a = 6 s (storey-plan's model).
    let model = storey_plan::ElevatorModel { speed_mps: 1.0, accel_mps2: 0.5, ..Default::default() };
    let expected = 4.0 / 1.0 + 1.0 / 0.5;
    assert!(close(model.time_s(4.0) - model.expected_wait_s - model.doors_s - model.boarding_s, expected, 1e-9));
    let mut t = 0.0;
    while s.elevators.floor_of(car) != Some(1) || s.elevators.cars[car].door <= 0.0 {
        s.step(0.01);
        t += 0.01;
        assert!(t < 30.0, "car never arrived");
    }
    assert!(close(t, expected, 0.1), "ride took {t} s, expected {expected}");
    let t_arrive = t;
    while s.elevators.cars[car].door < 1.0 {
        s.step(0.01);
        t += 0.01;
    }
    assert!(close(t - t_arrive, 2.0, 0.05), "doors opened in {} s", t - t_arrive);
}

#[test]
fn people_walk_the_corridors_and_ride_between_floors() {
    let mut s = Sim::new(BuildingSpec::builtin("A").expect("A"));
    let start: Vec<([f64; 2], usize)> = s.people.iter().map(|p| (p.position, p.floor)).collect();
    let mut rode = false;
    for _ in 0..1800 {
        s.step(1.0);
        rode |= s.people.iter().any(|p| matches!(p.activity, storey_sim::Activity::Riding { .. }));
    }
    let moved = s
        .people
        .iter()
        .zip(&start)
        .filter(|(p, (q, _))| ((p.position[0] - q[0]).powi(2) + (p.position[1] - q[1]).powi(2)).sqrt() > 1.0);
    assert!(moved.count() >= s.people.len() / 2, "people hardly moved");
    assert!(rode, "nobody rode an elevator in half an hour (trip chance 0.3)");
    for p in &s.people {
        let b = s.world.floors[p.floor].bounds;
        assert!(p.position[0] > b[0] && p.position[0] < b[2] && p.position[1] > b[1] && p.position[1] < b[3]);
    }
}

#[test]
fn the_base_stops_at_a_wall_and_counts_the_collision() {
    let mut s = sim();
    s.place_robot("1", [17.0, 3.0, 0.0]).expect("robot");
    s.command(1.0, 0.0);
    s.step(6.0);
    let r = s.robot.clone().expect("robot");
    assert_eq!(r.collisions, 1, "one contact, counted once");
    assert!(r.pose[0] < 20.0 - 0.3 + 1e-6 && r.pose[0] > 19.5, "stopped at {}", r.pose[0]);
    // Odometry reads the distance with its 1 % scale error.
    let odo = s.take_odometry();
    let last = odo.last().expect("odometry");
    let travelled = r.pose[0] - 17.0;
    assert!(close(last.pose[0], travelled * 1.01, 0.05), "odometry {} for {travelled}", last.pose[0]);
}

#[test]
fn scans_are_deterministic_and_thread_count_independent() {
    let mut a = sim();
    a.place_robot("1", [5.0, 6.0, 0.2]).expect("robot");
    a.command(0.8, 0.3);
    a.step(1.0);
    let model = LidarModel::os1_64(512);
    let mut b = a.clone();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
    let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().expect("pool");
    let sa = one.install(|| a.lidar_scan(&model)).expect("scan");
    let sb = two.install(|| b.lidar_scan(&model)).expect("scan");
    assert_eq!(sa, sb);
    assert!(sa.points.len() > 30_000, "{}", sa.points.len());
    // Motion distortion: the last column fired 0.1 s after the first.
    let tmax = sa.t.iter().copied().fold(0.0f32, f32::max);
    assert!(tmax > 0.099 && tmax < 0.1);
}

#[test]
fn bad_specs_name_the_item() {
    let cases = [
        (TEST.replace("layout = \"box\"\n[[layouts]]", "layout = \"box\"\n[[walls]]\nfloor = \"9\"\npoints = [[0.0, 0.0], [1.0, 0.0]]\n[[layouts]]"), "walls[0]: floor `9` does not exist"),
        (TEST.replace("floors = [\"1\", \"2\"]", "floors = [\"1\", \"7\"]"), "elevators[0] (bank E): serves floor `7`"),
        (
            TEST.replace("walls = [{", "rooms = [{ n = 1, rect = [1.0, 10.0, 4.0, 14.0], door = \"south\" }, { n = 1, rect = [3.0, 11.0, 6.0, 14.0], door = \"south\" }]\nwalls = [{"),
            "room n=1: overlaps another room n=1",
        ),
        (TEST.replace("layout = \"box\"\n[[floors]]", "layout = \"boxy\"\n[[floors]]"), "floors[0] (1): layout `boxy` is not defined"),
        (
            TEST.replace("walls = [{", "rooms = [{ n = 1, rect = [1.0, 10.0, 4.0, 14.0], door = \"south\" }]\nfurniture = [{ rect = [2.4, 9.6, 2.8, 10.0], height_m = 2.0 }]\nwalls = [{"),
            "furniture[0]: blocks the doorway of room n=1",
        ),
        (TEST.replace("height_m = 3.0\nlayout = \"box\"\n[[layouts]]", "height_m = 3.0\nlayout = \"box\"\nbogus = 1\n[[layouts]]"), "unknown field `bogus`"),
    ];
    for (text, want) in cases {
        let err = BuildingSpec::parse(&text, "bad.toml").expect_err("must fail").to_string();
        assert!(err.contains(want) && err.starts_with("bad.toml"), "got `{err}`, want `{want}`");
    }
}

#[test]
fn the_shared_column_traversal_gives_the_per_ray_ranges() {
    // Building B with people, both cars' doors in every state, and origins in corridors,
    // rooms, the stairwell and inside a mirror-walled car.
    let mut s = Sim::new(BuildingSpec::builtin("B").expect("B"));
    s.step(120.0);
    s.elevators.hall_call(0, 2);
    let origins =
        [[3.0, 9.0], [20.0, 9.2], [25.1, 15.0], [12.0, 4.0], [2.0, 5.5], [5.4, 5.9], [7.8, 5.6], [44.0, 16.0]];
    let mut rng = storey_sim::rng::Rng::new(9);
    let mut checked = 0;
    for round in 0..6 {
        s.step(1.5);
        for k in [0usize, 2, 7] {
            let scene = s.scene(k);
            let z = s.world.floors[k].z0 + 0.65;
            for o in origins {
                let o = [o[0], o[1], z];
                for _ in 0..40 {
                    let az = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
                    let u = [az.cos(), az.sin()];
                    let col = scene.column(o, u, 120.0);
                    for _ in 0..8 {
                        let e = rng.range(-22.5, 22.5).to_radians();
                        let (ce, se) = (e.cos(), e.sin());
                        let a = scene.trace(o, [ce * u[0], ce * u[1], se], 120.0, 3);
                        let b = scene.column_beam(&col, ce, se, 120.0, 3);
                        match (a, b) {
                            (Some((ra, ma)), Some((rb, mb))) => {
                                assert!(
                                    (ra - rb).abs() < 1e-6 && ma == mb,
                                    "round {round} floor {k} {o:?} az {az} e {e}: {a:?} vs {b:?}"
                                )
                            }
                            (None, None) => {}
                            _ => panic!("round {round} floor {k} {o:?} az {az} e {e}: {a:?} vs {b:?}"),
                        }
                        checked += 1;
                    }
                }
            }
        }
    }
    assert!(checked > 30_000);
}

#[test]
fn a_through_car_opens_on_another_side_on_one_floor() {
    // E1's door is on the south on floor 1 and on the north on floor 2.
    let text = TEST.replace(
        "start_floor = \"1\" }]",
        "start_floor = \"1\", doors = [{ floor = \"2\", side = \"north\", width_m = 1.2 }] }]",
    );
    let mut s = Sim::new(BuildingSpec::parse(&text, "through").expect("spec"));
    let north = [0.0, 1.0, 0.0];
    let south = [0.0, -1.0, 0.0];
    // Floor 1: shut landing door at y = 8 (from the south hall); floor 2: at y = 10 (from the north).
    assert!(close(s.scene(0).cast([9.0, 6.0, 1.0], north, 100.0).expect("door").t, 2.0, 1e-9));
    let d2 = s.scene(1).cast([9.0, 12.0, 5.0], south, 100.0).expect("door");
    assert!(close(d2.t, 2.0, 1e-9) && !d2.mirror, "{d2:?}");
    // On floor 2 the south side is a mirror car wall now.
    let inside = s.scene(1).cast([9.0, 9.0, 5.0], south, 100.0).expect("car wall");
    assert!(close(inside.t, 1.0, 1e-9) && inside.mirror, "{inside:?}");
    // The graph's hall node on floor 2 stands north of the car; the door opens there.
    let hall = s.graph.nodes.iter().find(|n| n.name.as_deref() == Some("E1-hall@2")).expect("hall");
    assert!(close(hall.position[1], 10.6, 1e-9), "{:?}", hall.position);
    let car = s.elevators.hall_call(0, 1).expect("car");
    for _ in 0..2000 {
        s.step(0.01);
        if s.elevators.door_on(car, 1) > 0.99 {
            break;
        }
    }
    assert!(s.elevators.door_on(car, 1) > 0.99);
    let open = s.scene(1).cast([9.0, 12.0, 5.0], south, 100.0).expect("through");
    assert!(open.t > 3.0, "{open:?}");
    let bad = TEST.replace(
        "start_floor = \"1\" }]",
        "start_floor = \"1\", doors = [{ floor = \"3\", side = \"north\", width_m = 1.0 }] }]",
    );
    let err = BuildingSpec::parse(&bad, "bad.toml").expect_err("floor 3 is not served").to_string();
    assert!(err.contains("car E1") && err.contains("door on floor `3`"), "{err}");
}

#[test]
fn the_imu_reads_turn_rate_and_centripetal_acceleration() {
    let mut s = sim();
    s.place_robot("1", [10.0, 12.0, 0.0]).expect("robot");
    s.command(0.5, 0.5);
    s.step(3.0);
    s.take_imu();
    s.step(5.0);
    let imu = s.take_imu();
    assert!((imu.len() as i64 - 500).abs() <= 2, "{} samples in 5 s at 100 Hz", imu.len());
    let n = imu.len() as f64;
    let gyro = imu.iter().map(|m| m.gyro_z).sum::<f64>() / n;
    let (ax, ay) = (imu.iter().map(|m| m.accel[0]).sum::<f64>() / n, imu.iter().map(|m| m.accel[1]).sum::<f64>() / n);
    // Steady circle: ω = 0.5 (+0.002 bias), v·ω = 0.25 (-0.01 bias), no along-track acceleration (+0.02).
    assert!((gyro - 0.502).abs() < 0.002, "gyro {gyro}");
    assert!((ay - 0.24).abs() < 0.01, "centripetal {ay}");
    assert!((ax - 0.02).abs() < 0.01, "along-track {ax}");
}

#[test]
fn people_keep_to_the_schedule() {
    let text = storey_sim::BUILDING_A.replace("[people]\n", "[people]\nschedule = [[0.0, 30.0]]\n");
    let mut s = Sim::new(BuildingSpec::parse(&text, "scheduled A").expect("spec"));
    s.step(30.0);
    let walking_early = s.people.iter().filter(|p| !matches!(p.activity, storey_sim::Activity::Pausing { .. })).count();
    s.step(300.0);
    // Trips that began before 30 s are over; none began after.
    assert!(walking_early > 0, "nobody set off within the window");
    for p in &s.people {
        assert!(
            matches!(p.activity, storey_sim::Activity::Pausing { until } if until.is_infinite()),
            "{:?}",
            p.activity
        );
    }
    let bad = storey_sim::BUILDING_A.replace("[people]\n", "[people]\nschedule = [[10.0, 5.0]]\n");
    let err = BuildingSpec::parse(&bad, "bad.toml").expect_err("bad window").to_string();
    assert!(err.contains("people.schedule[0]"), "{err}");
}

#[test]
fn a_person_sent_to_a_room_walks_there_and_bad_requests_are_errors() {
    let mut s = Sim::new(BuildingSpec::builtin("B").expect("built-in"));
    s.people.clear();
    let node = |s: &Sim, name: &str| {
        let n = &s.graph.nodes[s.planner.find(name).expect("node")];
        (n.floor.0 as usize, n.position)
    };
    let (floor, start) = node(&s, "305");
    let (_, goal) = node(&s, "313");
    let i = s.add_person(floor, start);
    assert!(s.send_person(i + 1, "313").is_err(), "no such person");
    assert!(s.send_person(i, "no-such-room").is_err(), "no such node");
    s.send_person(i, "313").expect("route");
    let dist =
        |s: &Sim| ((s.people[i].position[0] - goal[0]).powi(2) + (s.people[i].position[1] - goal[1]).powi(2)).sqrt();
    let d0 = dist(&s);
    let mut closest = d0;
    for _ in 0..600 {
        s.step(0.1);
        closest = closest.min(dist(&s));
    }
    // The route runs through the node (at the room's door) into the room.
    assert!(d0 > 5.0 && closest < 1.5, "from {d0:.1} m to {closest:.1} m of 313");
    assert_eq!(s.people[i].floor, floor);
}

/// Building B's lobby on floor 2 where a simulated day deadlocked (issue 23's day 2): the
/// robot waits at the hall node, a person walking past it is pinned between the robot,
/// the wall and their way, and both waited for good (the robot let ten cars go). A
/// person held this way gives up the walk after `people.walk.give_up_s` (10 s; and 4 s
/// when the spec says so).
#[test]
fn a_person_pinned_beside_the_waiting_robot_gives_up_the_walk() {
    for ((start, room), give_up_s) in
        [([7.27, 7.15], "213"), ([8.3, 7.0], "501")].into_iter().flat_map(|c| [(c, 10.0), (c, 4.0)])
    {
        let mut spec = BuildingSpec::builtin("B").expect("built-in");
        spec.people.walk.give_up_s = give_up_s;
        let mut s = Sim::new(spec);
        s.people.clear();
        s.place_robot("2", [7.823, 7.589, -1.606]).expect("robot");
        let i = s.add_person(1, start);
        s.send_person(i, room).expect("route");
        let (mut held, mut longest, mut at) = (0.0f64, 0.0f64, s.people[i].position);
        for _ in 0..600 {
            s.step(0.1);
            let p = &s.people[i];
            if matches!(p.activity, Activity::Walking) && (p.position[0] - at[0]).hypot(p.position[1] - at[1]) < 0.3 {
                held += 0.1;
            } else {
                (held, at) = (0.0, p.position);
            }
            longest = longest.max(held);
        }
        eprintln!("from {start:?} to {room}, giving up after {give_up_s} s: held {longest:.1} s");
        assert!(
            longest < give_up_s + 1.0,
            "from {start:?} to {room}: held walking in one spot for {longest:.1} s (gives up after {give_up_s} s)"
        );
    }
}
