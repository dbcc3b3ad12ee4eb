//! The timed elastic band in closed loop with a unicycle base (10 Hz, the base's own
//! acceleration limits), in scenes whose geometry is known exactly: the bounds are that
//! geometry (clearances, goal distances, the limits themselves).

use storey_plan::teb::{DynamicObstacle, Footprint, Kinematics, Teb, TebOptions, TebProblem, TebStop};

const DT: f64 = 0.1;

fn square() -> Footprint {
    Footprint::new(&[[0.3, 0.3], [-0.3, 0.3], [-0.3, -0.3], [0.3, -0.3]]).unwrap()
}

/// Points every 5 cm along a segment.
fn wall(a: [f64; 2], b: [f64; 2]) -> Vec<[f64; 2]> {
    let n = ((b[0] - a[0]).hypot(b[1] - a[1]) / 0.05).ceil() as usize;
    (0..=n)
        .map(|i| {
            let f = i as f64 / n as f64;
            [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
        })
        .collect()
}

/// A corridor along x from 0 to `len`, `width` wide, centred on y = 0.
fn corridor(len: f64, width: f64) -> Vec<[f64; 2]> {
    let h = width / 2.0;
    let mut w = wall([-1.0, h], [len + 1.0, h]);
    w.extend(wall([-1.0, -h], [len + 1.0, -h]));
    w
}

struct Run {
    poses: Vec<[f64; 3]>,
    commands: Vec<[f64; 2]>,
    min_clearance_m: f64,
    min_person_m: f64,
    time_s: f64,
    arrived: bool,
    replans: usize,
}

/// Drives from `start` along `path` until within 0.1 m of its end (or `limit_s`).
fn drive(
    o: &TebOptions,
    start: [f64; 3],
    path: &[[f64; 2]],
    reverse: bool,
    walls: &[[f64; 2]],
    people: &[DynamicObstacle],
    limit_s: f64,
) -> Run {
    let fp = square();
    let mut teb = Teb::new(o.clone(), fp.clone()).unwrap();
    let mut x = start;
    let mut vel = [0.0, 0.0];
    let goal = *path.last().unwrap();
    let mut run = Run {
        poses: vec![x],
        commands: vec![],
        min_clearance_m: f64::INFINITY,
        min_person_m: f64::INFINITY,
        time_s: 0.0,
        arrived: false,
        replans: 0,
    };
    let mut t = 0.0;
    while t < limit_s {
        if (x[0] - goal[0]).hypot(x[1] - goal[1]) < 0.1 {
            run.arrived = true;
            break;
        }
        let now: Vec<DynamicObstacle> = people
            .iter()
            .map(|p| DynamicObstacle {
                position: [p.position[0] + p.velocity[0] * t, p.position[1] + p.velocity[1] * t],
                ..*p
            })
            .collect();
        let problem =
            TebProblem { start: x, velocity: vel, path, goal_heading: None, reverse, obstacles: walls, people: &now };
        let cmd = match teb.plan(&problem) {
            Ok(c) => {
                run.replans += c.replanned as usize;
                [c.v_mps, c.w_rps]
            }
            Err(TebStop::Blocked) => [0.0, 0.0],
            Err(e) => panic!("at {x:?}: {e:?}"),
        };
        run.commands.push(cmd);
        // The base: its acceleration limits, then a unicycle step.
        let v = vel[0] + (cmd[0] - vel[0]).clamp(-o.a_max_mps2 * DT, o.a_max_mps2 * DT);
        let w = vel[1] + (cmd[1] - vel[1]).clamp(-o.alpha_max_rps2 * DT, o.alpha_max_rps2 * DT);
        vel = [v, w];
        let m = x[2] + w * DT / 2.0;
        x = [x[0] + v * DT * m.cos(), x[1] + v * DT * m.sin(), x[2] + w * DT];
        t += DT;
        run.poses.push(x);
        for p in walls {
            run.min_clearance_m = run.min_clearance_m.min(fp.clearance(x, *p).distance_m);
        }
        for p in people {
            let c = [p.position[0] + p.velocity[0] * t, p.position[1] + p.velocity[1] * t];
            run.min_person_m = run.min_person_m.min(fp.clearance(x, c).distance_m - p.radius_m);
        }
    }
    run.time_s = t;
    run
}

fn straight(len: f64) -> Vec<[f64; 2]> {
    (0..=(len / 0.1) as usize).map(|i| [i as f64 * 0.1, 0.0]).collect()
}

#[test]
fn a_free_corridor_is_driven_at_the_limits_without_exceeding_them() {
    let o = TebOptions::default();
    let run = drive(&o, [0.0, 0.0, 0.0], &straight(8.0), false, &corridor(8.0, 2.0), &[], 30.0);
    assert!(run.arrived, "{:?}", run.poses.last());
    // The ideal time: accelerate at a_max to v_max, cruise, brake.
    let (v, a) = (o.v_max_mps, o.a_max_mps2);
    let ideal = 8.0 / v + v / a;
    eprintln!("free corridor: {:.1} s (ideal {ideal:.1} s), min clearance {:.2} m", run.time_s, run.min_clearance_m);
    assert!(run.time_s <= 1.3 * ideal, "{:.1} s vs ideal {ideal:.1} s", run.time_s);
    assert!(run.commands.iter().all(|c| c[0] <= o.v_max_mps + 1e-9
        && c[0] >= -o.v_max_reverse_mps - 1e-9
        && c[1].abs() <= o.w_max_rps + 1e-9));
    assert!(run.min_clearance_m > 0.6, "it kept to the middle: {}", run.min_clearance_m);
}

#[test]
fn it_drives_round_a_box_on_the_route_keeping_its_clearance() {
    let o = TebOptions::default();
    let mut walls = corridor(8.0, 3.0);
    // A 0.6 m box in the middle of the corridor, on the route.
    for (a, b) in
        [([3.7, -0.3], [4.3, -0.3]), ([4.3, -0.3], [4.3, 0.3]), ([4.3, 0.3], [3.7, 0.3]), ([3.7, 0.3], [3.7, -0.3])]
    {
        walls.extend(wall(a, b));
    }
    let run = drive(&o, [0.0, 0.0, 0.0], &straight(8.0), false, &walls, &[], 40.0);
    eprintln!(
        "box: arrived {} in {:.1} s, min clearance {:.3} m, {} replans",
        run.arrived, run.time_s, run.min_clearance_m, run.replans
    );
    assert!(run.arrived, "{:?}", run.poses.last());
    assert!(run.min_clearance_m >= 0.05, "came within {:.3} m of the box or walls", run.min_clearance_m);
    let free = drive(&o, [0.0, 0.0, 0.0], &straight(8.0), false, &corridor(8.0, 3.0), &[], 40.0).time_s;
    assert!(run.time_s <= 1.5 * free, "{:.1} s round the box, {free:.1} s without it", run.time_s);
}

#[test]
fn it_leaves_backwards_when_asked_keeping_its_heading() {
    let o = TebOptions::default();
    // A car 1.4 m wide around the robot, open behind: back out 2 m.
    let mut walls = wall([0.8, -0.7], [0.8, 0.7]);
    walls.extend(wall([-0.9, 0.7], [0.8, 0.7]));
    walls.extend(wall([-0.9, -0.7], [0.8, -0.7]));
    let path: Vec<[f64; 2]> = (0..=20).map(|i| [-0.1 * i as f64, 0.0]).collect();
    let run = drive(&o, [0.0, 0.0, 0.0], &path, true, &walls, &[], 20.0);
    eprintln!("reverse: arrived {} in {:.1} s, min clearance {:.3} m", run.arrived, run.time_s, run.min_clearance_m);
    assert!(run.arrived, "{:?}", run.poses.last());
    assert!(run.commands.iter().all(|c| c[0] <= 1e-9), "drove forwards");
    assert!(
        run.poses.iter().all(|p| p[2].abs() < 0.15),
        "turned: {:?}",
        run.poses.iter().map(|p| p[2]).fold(0.0f64, |a, b| a.max(b.abs()))
    );
    assert!(run.min_clearance_m > 0.0);
}

#[test]
fn it_passes_a_person_walking_the_other_way() {
    let o = TebOptions::default();
    let person = DynamicObstacle { position: [7.0, 0.1], velocity: [-0.8, 0.0], radius_m: 0.25 };
    let run = drive(&o, [0.0, 0.0, 0.0], &straight(8.0), false, &corridor(8.0, 2.4), &[person], 30.0);
    eprintln!(
        "person: arrived {} in {:.1} s, min distance to them {:.3} m, walls {:.3} m",
        run.arrived, run.time_s, run.min_person_m, run.min_clearance_m
    );
    assert!(run.arrived);
    assert!(run.min_person_m > 0.05, "came within {:.3} m of the person", run.min_person_m);
    let free = drive(&o, [0.0, 0.0, 0.0], &straight(8.0), false, &corridor(8.0, 2.4), &[], 30.0).time_s;
    assert!(run.time_s <= 1.5 * free, "{:.1} s past the person, {free:.1} s without them", run.time_s);
    assert!(run.min_clearance_m > 0.0);
}

#[test]
fn a_car_like_band_never_turns_tighter_than_its_radius() {
    let o = TebOptions { kinematics: Kinematics::CarLike { min_turning_radius_m: 1.0 }, ..TebOptions::default() };
    // A quarter turn of radius 2 m.
    let path: Vec<[f64; 2]> = (0..=40)
        .map(|i| {
            let a = i as f64 / 40.0 * std::f64::consts::FRAC_PI_2;
            [2.0 * a.sin(), 2.0 - 2.0 * a.cos()]
        })
        .collect();
    let run = drive(&o, [0.0, 0.0, 0.0], &path, false, &[], &[], 20.0);
    assert!(run.arrived);
    let tight = run.commands.iter().filter(|c| c[1].abs() > c[0].abs() / 1.0 + 0.05).count();
    assert!(tight <= 1, "{tight} commands turned tighter than 1 m");
}

#[test]
fn a_wall_across_the_way_blocks_and_bad_input_is_refused() {
    let o = TebOptions::default();
    let mut teb = Teb::new(o.clone(), square()).unwrap();
    let walls = wall([0.45, -5.0], [0.45, 5.0]);
    let p = TebProblem {
        start: [0.0; 3],
        velocity: [0.0; 2],
        path: &straight(3.0),
        goal_heading: None,
        reverse: false,
        obstacles: &walls,
        people: &[],
    };
    // The wall is 15 cm ahead of the footprint, 10 m wide, the route goes through it.
    let mut blocked = 0;
    for _ in 0..5 {
        blocked += (teb.plan(&p) == Err(TebStop::Blocked)) as usize;
    }
    assert!(blocked >= 4, "{blocked} of 5 cycles blocked");
    let nan = TebProblem { start: [f64::NAN, 0.0, 0.0], ..p };
    assert_eq!(teb.plan(&nan), Err(TebStop::NoPath));
    let empty = TebProblem { path: &[], ..p };
    assert_eq!(teb.plan(&empty), Err(TebStop::NoPath));
    let bad = TebOptions { dt_hysteresis_s: 1.0, ..TebOptions::default() };
    let e = Teb::new(bad, square()).unwrap_err().to_string();
    assert!(e.contains("teb.dt_hysteresis_s"), "{e}");
    for n in [0, 5] {
        let bad = TebOptions { alternative_outer_iterations: n, ..TebOptions::default() };
        let e = Teb::new(bad, square()).unwrap_err().to_string();
        assert!(e.contains("teb.alternative_outer_iterations"), "{n}: {e}");
    }
}

/// Fewer outer iterations for the bands not driving: the same first band (the driving
/// one is optimised as before), and the robot still gets through the corridor past a
/// person.
#[test]
fn fewer_iterations_for_the_alternatives_still_pass_a_person() {
    let o = TebOptions { alternative_outer_iterations: 2, ..TebOptions::default() };
    let person = DynamicObstacle { position: [7.0, 0.1], velocity: [-0.8, 0.0], radius_m: 0.25 };
    let run = drive(&o, [0.0, 0.0, 0.0], &straight(8.0), false, &corridor(8.0, 2.4), &[person], 30.0);
    assert!(run.arrived);
    assert!(run.min_person_m > 0.05, "came within {:.3} m of the person", run.min_person_m);
    assert!(run.min_clearance_m > 0.0);
}

/// A person who walked into a corner of the footprint does not hold the base for ever:
/// the band may back away from them, never deeper in.
#[test]
fn an_obstacle_inside_a_corner_lets_the_base_move_away() {
    let o = TebOptions::default();
    let mut teb = Teb::new(o, square()).unwrap();
    // Points of a person's arc inside the front-left corner, and the route straight on.
    let walls: Vec<[f64; 2]> = (0..6).map(|i| [0.25 + 0.02 * i as f64, 0.25 - 0.02 * i as f64]).collect();
    let path: Vec<[f64; 2]> = (0..=30).map(|i| [-0.1 * i as f64, 0.0]).collect();
    let p = TebProblem {
        start: [0.0; 3],
        velocity: [0.0; 2],
        path: &path,
        goal_heading: None,
        reverse: true,
        obstacles: &walls,
        people: &[],
    };
    let c = teb.plan(&p).expect("backs away");
    assert!(c.v_mps < 0.0, "{c:?}");
    // Forward, into them: blocked.
    let ahead: Vec<[f64; 2]> = (0..=30).map(|i| [0.1 * i as f64, 0.2]).collect();
    let mut teb = Teb::new(TebOptions::default(), square()).unwrap();
    let p = TebProblem { path: &ahead, reverse: false, ..p };
    match teb.plan(&p) {
        Err(TebStop::Blocked) => {}
        Ok(c) => {
            // Any motion it allows must not take the corner deeper into the person.
            let fp = square();
            let next = [c.v_mps * 0.1, 0.0, c.w_rps * 0.1];
            let worst =
                |x: [f64; 3]| walls.iter().map(|w| fp.clearance(x, *w).distance_m).fold(f64::INFINITY, f64::min);
            assert!(worst(next) >= worst([0.0; 3]) - 0.011, "{c:?}");
        }
        Err(e) => panic!("{e:?}"),
    }
}

/// Two people standing on the route, 2 m apart and on opposite sides of it: the bands are
/// in distinct homotopy classes (they pass the first person on different sides), and the
/// robot slaloms through without touching either.
#[test]
fn two_people_on_the_route_give_bands_in_distinct_classes_and_a_way_through() {
    let o = TebOptions::default();
    let people = [
        DynamicObstacle { position: [3.0, 0.15], velocity: [0.0, 0.0], radius_m: 0.25 },
        DynamicObstacle { position: [5.0, -0.15], velocity: [0.0, 0.0], radius_m: 0.25 },
    ];
    let walls = corridor(8.0, 3.0);
    let path = straight(8.0);
    // Facing them from 1 m before the first: the bands pass it on both sides.
    let mut teb = Teb::new(o.clone(), square()).unwrap();
    let p = TebProblem {
        start: [2.0, 0.0, 0.0],
        velocity: [0.0; 2],
        path: &path,
        goal_heading: None,
        reverse: false,
        obstacles: &walls,
        people: &people,
    };
    for _ in 0..3 {
        teb.plan(&p).expect("a way round");
    }
    // The side of person 0 each band passes on: its y where it crosses x = 3.
    let sides: Vec<f64> = teb
        .bands()
        .map(|b| {
            let k = b.poses.iter().position(|q| q[0] >= 3.0).expect("reaches x = 3");
            b.poses[k][1] - 0.15
        })
        .collect();
    assert!(sides.len() >= 2, "{} bands", sides.len());
    assert!(sides.iter().any(|&y| y > 0.3) && sides.iter().any(|&y| y < -0.3), "{sides:?}");
    let run = drive(&o, [0.0, 0.0, 0.0], &path, false, &walls, &people, 30.0);
    eprintln!("two people: arrived {} in {:.1} s, closest {:.3} m", run.arrived, run.time_s, run.min_person_m);
    assert!(run.arrived && run.min_person_m > 0.05, "closest {:.3} m", run.min_person_m);
    assert!(run.min_clearance_m > 0.0);
}

/// A band may plan to stop harder than the base can brake: at 1.2 m/s with a wall 0.5 m
/// ahead of the footprint (braking at 0.8 m/s² takes 0.9 m) no command is given and the
/// base brakes; at 0.3 m/s (6 cm to brake) the same scene gives one.
#[test]
fn a_command_the_base_cannot_brake_from_in_time_is_refused() {
    let walls = wall([0.8, -2.0], [0.8, 2.0]);
    let path: Vec<[f64; 2]> = (0..=4).map(|i| [0.1 * i as f64, 0.0]).collect();
    let problem = |v: f64| TebProblem {
        start: [0.0; 3],
        velocity: [v, 0.0],
        path: &path,
        goal_heading: None,
        reverse: false,
        obstacles: &walls,
        people: &[],
    };
    let mut teb = Teb::new(TebOptions::default(), square()).unwrap();
    assert_eq!(teb.plan(&problem(1.2)), Err(TebStop::Blocked));
    let mut teb = Teb::new(TebOptions::default(), square()).unwrap();
    let c = teb.plan(&problem(0.3)).expect("slow enough to stop");
    assert!(c.v_mps.is_finite() && c.v_mps >= 0.0, "{c:?}");
    let bad = TebOptions { control_period_s: 0.0, ..TebOptions::default() };
    assert!(Teb::new(bad, square()).unwrap_err().to_string().contains("teb.control_period_s"));
    let bad = TebOptions { max_classes: 0, ..TebOptions::default() };
    assert!(Teb::new(bad, square()).unwrap_err().to_string().contains("teb.max_classes"));
}
