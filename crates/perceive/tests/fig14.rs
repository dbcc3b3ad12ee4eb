//! The drivable region in building B's elevator lobby with its real (simulated) mirror cars,
//! one test per panel of the seed paper's Fig. 14: (a) waiting before the doors open, (b)-(c)
//! the doors open, (d)-(f) aboard with a person. Car A1's interior is x 4.4-6.4 m, y 4.8-7.0 m
//! on floor 1, its door the 1 m opening at y = 7.0 around x = 5.4; the lobby lies north of it.
//! Both 2D lasers are the simulator's RPLIDAR models at their mounts.

use storey_perceive::{DrivableOptions, DrivableRegion, drivable_region};
use storey_sim::{BuildingSpec, LaserModel, Sim};

const CAR: [f64; 4] = [4.4, 4.8, 6.4, 7.0];
const DOOR: [f64; 2] = [5.4, 7.0];
/// In the lobby, 1.3 m in front of the door, facing it.
const LOBBY: [f64; 3] = [5.4, 8.3, -std::f64::consts::FRAC_PI_2];
/// In the car's middle, facing the door.
const ABOARD: [f64; 3] = [5.4, 5.9, std::f64::consts::FRAC_PI_2];

struct Scene {
    sim: Sim,
    pose: [f64; 3],
}

impl Scene {
    /// Building B with nobody but `people` on floor 1, the robot at `pose`, car A1's doors
    /// open (held) or shut.
    fn new(pose: [f64; 3], open: bool, people: &[[f64; 2]]) -> Scene {
        let mut sim = Sim::new(BuildingSpec::builtin("B").expect("B"));
        sim.people.clear();
        for p in people {
            sim.add_person(0, *p);
        }
        sim.place_robot("1", pose).expect("robot");
        let car = sim.world.cars.iter().position(|c| c.name == "A1").expect("car A1");
        if open {
            sim.elevators.car_call(car, 0);
            sim.elevators.cars[car].hold = true;
            for _ in 0..40 {
                sim.step(0.1);
            }
            assert!(sim.elevators.door_on(car, 0) > 0.99, "A1's doors did not open");
        } else {
            sim.step(0.1);
            assert!(sim.elevators.door_on(car, 0) < 1e-6, "A1's doors are not shut");
        }
        Scene { sim, pose }
    }

    /// Both lasers' returns in the base frame, less those whose beam falls in `drop`
    /// (scanner angle ranges, rad): the returns a laser misses.
    fn returns(&mut self, drop: &[(f64, f64)]) -> Vec<[f64; 2]> {
        let mut pts = Vec::new();
        for m in [LaserModel::front(), LaserModel::rear()] {
            let mut scan = self.sim.laser_scan(&m).expect("scan");
            for (i, r) in scan.ranges.iter_mut().enumerate() {
                let a = scan.angle_min + i as f64 * scan.angle_increment;
                if drop.iter().any(|&(lo, hi)| a >= lo && a <= hi) {
                    *r = f32::INFINITY;
                }
            }
            pts.extend(m.to_base(&scan));
        }
        pts
    }

    fn region(&mut self, drop: &[(f64, f64)]) -> DrivableRegion {
        drivable_region(&self.returns(drop), &DrivableOptions::default()).expect("region")
    }

    /// A building-frame point in the base frame.
    fn to_base(&self, w: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.pose[2].sin_cos();
        let (dx, dy) = (w[0] - self.pose[0], w[1] - self.pose[1]);
        [c * dx + s * dy, -s * dx + c * dy]
    }

    /// A base-frame point in the building frame.
    fn to_world(&self, b: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.pose[2].sin_cos();
        [self.pose[0] + c * b[0] - s * b[1], self.pose[1] + s * b[0] + c * b[1]]
    }
}

/// The region's cells in the building frame.
fn cells(s: &Scene, r: &DrivableRegion) -> Vec<[f64; 2]> {
    (0..r.cells.len()).filter(|&i| r.cells[i]).map(|i| s.to_world(r.grid.center(i))).collect()
}

fn in_car(p: [f64; 2], margin: f64) -> bool {
    p[0] > CAR[0] + margin && p[0] < CAR[2] - margin && p[1] > CAR[1] + margin && p[1] < CAR[3] - margin
}

/// (a) Waiting in the lobby, doors shut: no region through the door, none behind a person
/// waiting beside the robot.
#[test]
fn fig14a_doors_shut_no_region_through_the_door_or_behind_a_waiting_person() {
    let mut s = Scene::new(LOBBY, false, &[]);
    let r = s.region(&[]);
    let inside = cells(&s, &r).into_iter().filter(|p| p[1] < DOOR[1]).count();
    assert_eq!(inside, 0, "{inside} region cells beyond the shut door");
    assert!(r.contains(s.to_base([5.4, 7.6])), "in front of the door");
    // A person 1 m to the robot's right: 0.7 m further along the same line is free without
    // them and not in the region with them.
    let person = [4.4, 8.3];
    let behind = [3.7, 8.3];
    assert!(r.contains(s.to_base(behind)), "the spot behind the person is drivable when nobody is there");
    let mut s = Scene::new(LOBBY, false, &[person]);
    let r = s.region(&[]);
    assert!(!r.contains(s.to_base(behind)), "the region goes behind the person");
    assert!(!r.contains(s.to_base(person)));
}

/// (b) Doors open: the region reaches into the car and never through its walls, also when
/// the lasers miss a stretch of them (a 10° gap of returns in each scanner).
#[test]
fn fig14b_doors_open_the_region_reaches_into_the_car_not_through_its_walls() {
    for drop in [vec![], vec![(-0.35, -0.18), (0.1, 0.27)]] {
        let mut s = Scene::new(LOBBY, true, &[]);
        let r = s.region(&drop);
        let cs = cells(&s, &r);
        let deep = cs.iter().filter(|p| in_car(**p, 0.0) && p[1] < 6.4).count();
        assert!(deep > 20, "only {deep} region cells 0.6 m or more into the car (drop {drop:?})");
        let leaked: Vec<_> = cs.iter().filter(|p| p[1] < DOOR[1] - 0.05 && !in_car(**p, 0.0)).collect();
        assert!(
            leaked.is_empty(),
            "region cells through the car's walls: {:?} (drop {drop:?})",
            &leaked[..leaked.len().min(5)]
        );
        // The boarding goal for the car's centre lies inside the car, clear of its walls.
        let goal = s.to_world(r.nearest(s.to_base([5.4, 5.9])).expect("goal"));
        assert!(in_car(goal, 0.25), "goal {goal:?}");
        assert!(!r.boarded());
    }
}

/// (c) A person in the open car: no region around them.
#[test]
fn fig14c_a_person_in_the_car_has_no_region_around_them() {
    let person = [5.0, 5.6];
    let mut s = Scene::new(LOBBY, true, &[person]);
    let r = s.region(&[]);
    let near: Vec<_> =
        cells(&s, &r).into_iter().filter(|p| (p[0] - person[0]).hypot(p[1] - person[1]) < 0.45).collect();
    assert!(near.is_empty(), "region cells within 0.45 m of the person: {near:?}");
    assert!(cells(&s, &r).iter().any(|p| in_car(*p, 0.0)), "the rest of the car is still reachable");
}

/// (d) Aboard, doors shut: the boarded test holds; (e) doors open: it does not.
#[test]
fn fig14d_e_aboard_the_test_holds_with_the_door_shut_and_not_with_it_open() {
    let mut shut = Scene::new(ABOARD, false, &[]);
    let r = shut.region(&[]);
    eprintln!("aboard, shut: r_max {:.2} m", r.r_max_m);
    assert!(r.boarded(), "r_max {:.2} m", r.r_max_m);
    assert!(cells(&shut, &r).iter().all(|p| in_car(*p, 0.0)), "the region leaves the shut car");
    let mut open = Scene::new(ABOARD, true, &[]);
    let r = open.region(&[]);
    eprintln!("aboard, open: r_max {:.2} m", r.r_max_m);
    assert!(!r.boarded(), "r_max {:.2} m", r.r_max_m);
    assert!(cells(&open, &r).iter().any(|p| p[1] > DOOR[1] + 0.5), "the region reaches out into the lobby");
}

/// (f) Aboard with a person, doors shut: boarded, and the region only inside the car, none
/// next to the person.
#[test]
fn fig14f_aboard_with_a_person_the_region_is_in_the_car_only() {
    let person = [4.85, 5.3];
    let mut s = Scene::new(ABOARD, false, &[person]);
    let r = s.region(&[]);
    assert!(r.boarded(), "r_max {:.2} m", r.r_max_m);
    let cs = cells(&s, &r);
    assert!(!cs.is_empty() && cs.iter().all(|p| in_car(*p, 0.0)));
    assert!(cs.iter().all(|p| (p[0] - person[0]).hypot(p[1] - person[1]) >= 0.45), "region next to the person");
}
