//! The running building: elevator cars, people and (optionally) the robot, stepped in
//! fixed increments; sensors are cast against the state of the moment.

mod people;

use people::destinations;

use crate::camera::{CameraImage, CameraModel, View};
use crate::elevator::Elevators;
use crate::error::{Error, Result};
use crate::graph::{DOOR_STANDOFF_M, building_graph};
use crate::raycast::{Cylinder, Scene};
use crate::rng::Rng;
use crate::sensors::{
    ImuModel, ImuSample, LaserModel, LaserScan, LidarModel, LidarScan, OdometryModel, OdometrySample, cast_laser,
    cast_lidar,
};
use crate::spec::{BuildingSpec, MarkerSpec};
use crate::world::{CELL_M, Segment, World, project_on_segment};
use std::collections::VecDeque;
use storey_map::{FloorId, Graph, NodeKind};
use storey_plan::{ElevatorModel, Leg, Planner, PlannerOptions};

/// How the simulated people weigh a ride against walking: their own, fixed model, not the
/// robot's planner defaults (which are tuned from the robot's measured rides). A change to
/// those must not change the simulated world: when the robot's elevator model went from
/// 72 s to 58 s, the people routed through other halls and every simulated day changed.
fn people_planner() -> PlannerOptions {
    let elevator = ElevatorModel { expected_wait_s: 50.0, doors_s: 8.0, boarding_s: 14.0, ..ElevatorModel::default() };
    PlannerOptions { elevator, ..PlannerOptions::default() }
}

/// Internal time step (s).
pub const STEP_S: f64 = 0.01;
/// The room the robot takes in a car, in people (a 0.6 m base with its box: EN 81-20
/// rates a person at 75 kg and 0.2 m² or so; the base covers about four).
pub const ROBOT_RIDERS: usize = 4;
/// A person this close to an open car door's centre stands in the doorway (m).
pub const DOORWAY_M: f64 = 0.35;

/// What a person is doing.
#[derive(Clone, Debug, PartialEq)]
pub enum Activity {
    /// Walking the waypoints.
    Walking,
    /// Standing in a room until the time.
    Pausing {
        /// Simulation time to leave.
        until: f64,
    },
    /// At the hall, waiting for a car of the bank.
    Waiting {
        /// Bank index.
        bank: usize,
        /// Floor to go to.
        to: usize,
    },
    /// In a car.
    Riding {
        /// Car index.
        car: usize,
        /// Floor to leave at.
        to: usize,
    },
}

/// A simulated person (a standing cylinder).
#[derive(Clone, Debug, PartialEq)]
pub struct Person {
    /// Floor index.
    pub floor: usize,
    /// Position (building frame).
    pub position: [f64; 2],
    /// Velocity (m/s).
    pub velocity: [f64; 2],
    /// Activity.
    pub activity: Activity,
    waypoints: VecDeque<[f64; 2]>,
    goal: Option<usize>,
    next_ride: Option<(usize, usize)>,
    /// Time (s) the person has been walking without getting anywhere (held in a balance of
    /// social forces, e.g. face to face with the robot in a corridor); negative while
    /// stepping aside (the time left of it).
    stuck_s: f64,
    /// Where the person was when `stuck_s` started counting.
    stuck_at: [f64; 2],
    /// Time (s) the person has been walking within `people.walk.stuck_radius_m` of
    /// `held_at`, stepping aside or not: past `people.walk.give_up_s` they give up the walk.
    held_s: f64,
    /// Where `held_s` started counting.
    held_at: [f64; 2],
}

/// Limits of the differential-drive base.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaseLimits {
    /// Top speed (m/s).
    pub v_max: f64,
    /// Top turn rate (rad/s).
    pub w_max: f64,
    /// Linear acceleration (m/s²).
    pub a_max: f64,
    /// Angular acceleration (rad/s²).
    pub alpha_max: f64,
    /// Footprint radius (m).
    pub radius: f64,
}

impl Default for BaseLimits {
    fn default() -> Self {
        BaseLimits { v_max: 1.2, w_max: 1.5, a_max: 0.8, alpha_max: 2.0, radius: 0.3 }
    }
}

/// One collision of the robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// Simulation time (s).
    pub time: f64,
    /// Floor index.
    pub floor: usize,
    /// Where the base would have moved (building frame).
    pub position: [f64; 2],
    /// With a person (else a wall, box or door).
    pub person: bool,
}

/// The simulated robot.
#[derive(Clone, Debug)]
pub struct Robot {
    /// True pose `[x, y, yaw]` (building frame).
    pub pose: [f64; 3],
    /// True floor.
    pub floor: usize,
    /// Linear velocity (m/s).
    pub v: f64,
    /// Angular velocity (rad/s).
    pub w: f64,
    /// Commanded `(v, w)`.
    pub command: (f64, f64),
    /// Limits.
    pub limits: BaseLimits,
    /// Collisions so far (each contact counted once).
    pub collisions: usize,
    /// The car it is riding between floors.
    pub riding: Option<usize>,
    /// Every collision: when, where and with what.
    pub contacts: Vec<Contact>,
    in_contact: bool,
    v_prev: f64,
    odometry_model: OdometryModel,
    imu_model: ImuModel,
    odom_pose: [f64; 3],
    odometry: Vec<OdometrySample>,
    imu: Vec<ImuSample>,
    history: VecDeque<(f64, [f64; 3])>,
    next_odom: f64,
    next_imu: f64,
}

/// The whole simulation.
#[derive(Clone, Debug)]
pub struct Sim {
    /// The building.
    pub world: World,
    /// Its graph in the building frame (truth).
    pub graph: Graph,
    /// Routes for people.
    pub planner: Planner,
    /// Elevator cars.
    pub elevators: Elevators,
    /// People.
    pub people: Vec<Person>,
    /// The robot, once placed.
    pub robot: Option<Robot>,
    /// Simulation time (s).
    pub time: f64,
    /// Ids of the docking markers covered (a cloth over them, a fault a test injects):
    /// the cameras see the wall behind.
    pub covered_markers: Vec<u32>,
    /// Something against the 3D LiDAR's window (a coat in a crowded car, a fault a test
    /// injects): its sweeps come with no returns, on time.
    pub lidar_covered: bool,
    rng: Rng,
    scans: u64,
}

use storey_cloud::pose::wrap;

impl Sim {
    /// A simulation of `spec` with its people placed at random destinations.
    pub fn new(spec: BuildingSpec) -> Sim {
        let world = World::new(spec);
        let graph = building_graph(&world);
        // The graph is generated from a validated spec (every edge joins nodes it made, on
        // one floor; default speeds): the planner's checks cannot fail on it.
        let planner = Planner::new(graph.clone(), &people_planner()).expect("a generated building graph");
        let elevators = Elevators::new(&world);
        let mut rng = Rng::new(world.spec.seed);
        let mut people = Vec::new();
        for k in 0..world.floors.len() {
            let dests: Vec<usize> = destinations(&graph, k);
            if dests.is_empty() {
                continue;
            }
            for _ in 0..world.spec.people.per_floor {
                let n = &graph.nodes[dests[rng.index(dests.len())]];
                people.push(Person {
                    floor: k,
                    position: n.position,
                    velocity: [0.0, 0.0],
                    activity: Activity::Pausing { until: rng.range(0.0, world.spec.people.pause_s) },
                    waypoints: VecDeque::new(),
                    goal: None,
                    next_ride: None,
                    stuck_s: 0.0,
                    stuck_at: n.position,
                    held_s: 0.0,
                    held_at: n.position,
                });
            }
        }
        Sim {
            world,
            graph,
            planner,
            elevators,
            people,
            robot: None,
            time: 0.0,
            covered_markers: Vec::new(),
            lidar_covered: false,
            rng,
            scans: 0,
        }
    }

    /// Puts the robot at `pose` on floor `floor` (by name).
    pub fn place_robot(&mut self, floor: &str, pose: [f64; 3]) -> Result<()> {
        let k =
            self.world.spec.floor_index(floor).ok_or_else(|| Error::Request(format!("no floor named `{floor}`")))?;
        self.robot = Some(Robot {
            pose,
            floor: k,
            v: 0.0,
            w: 0.0,
            command: (0.0, 0.0),
            limits: BaseLimits::default(),
            collisions: 0,
            riding: None,
            contacts: Vec::new(),
            in_contact: false,
            v_prev: 0.0,
            odometry_model: OdometryModel::default(),
            imu_model: ImuModel::default(),
            odom_pose: [0.0; 3],
            odometry: Vec::new(),
            imu: Vec::new(),
            history: VecDeque::from([(self.time, pose)]),
            next_odom: self.time,
            next_imu: self.time,
        });
        Ok(())
    }

    /// Moves the robot instantly (a kidnapping, a test putting it somewhere) to `pose` on
    /// floor index `floor`; an error for a floor the building does not have, a non-finite
    /// pose or no robot placed (a bad floor index used to panic at the next sensor cast).
    pub fn teleport_robot(&mut self, floor: usize, pose: [f64; 3]) -> Result<()> {
        let floors = self.world.floors.len();
        if floor >= floors {
            return Err(Error::Request(format!("no floor index {floor} (the building has {floors})")));
        }
        if pose.iter().any(|v| !v.is_finite()) {
            return Err(Error::Request(format!("pose {pose:?} is not finite")));
        }
        let t = self.time;
        let r = self.robot.as_mut().ok_or_else(|| Error::Request("no robot placed".into()))?;
        r.floor = floor;
        r.pose = pose;
        r.riding = None;
        r.history.clear();
        r.history.push_back((t, pose));
        Ok(())
    }

    /// Sets the robot's velocity command `(v, w)`.
    pub fn command(&mut self, v: f64, w: f64) {
        if let Some(r) = &mut self.robot {
            r.command = (v, w);
        }
    }

    /// Odometry messages since the last call.
    pub fn take_odometry(&mut self) -> Vec<OdometrySample> {
        self.robot.as_mut().map(|r| std::mem::take(&mut r.odometry)).unwrap_or_default()
    }

    /// IMU messages since the last call.
    pub fn take_imu(&mut self) -> Vec<ImuSample> {
        self.robot.as_mut().map(|r| std::mem::take(&mut r.imu)).unwrap_or_default()
    }

    /// Adds a person standing at `position` on floor `k` (stays until moved).
    pub fn add_person(&mut self, k: usize, position: [f64; 2]) -> usize {
        self.people.push(Person {
            floor: k,
            position,
            velocity: [0.0, 0.0],
            activity: Activity::Pausing { until: f64::INFINITY },
            waypoints: VecDeque::new(),
            goal: None,
            next_ride: None,
            stuck_s: 0.0,
            stuck_at: position,
            held_s: 0.0,
            held_at: position,
        });
        self.people.len() - 1
    }

    /// Sends person `i` walking to the graph node `node` (a name as the route planner
    /// takes it, e.g. a room number) along the building's routes, as their own trips go;
    /// on arrival they pause, then carry on with ordinary trips.
    pub fn send_person(&mut self, i: usize, node: &str) -> Result<()> {
        if i >= self.people.len() {
            return Err(Error::Request(format!("no person {i} (there are {})", self.people.len())));
        }
        let goal = self.planner.find(node).map_err(|e| Error::Request(format!("node `{node}`: {e}")))?;
        self.route_person(i, goal);
        if matches!(self.people[i].activity, Activity::Walking) {
            Ok(())
        } else {
            Err(Error::Request(format!("person {i} has no route to `{node}`")))
        }
    }

    /// The landing-door leaves of floor `k` now (none where a car stands with open doors).
    pub fn doors(&self, k: usize) -> impl Iterator<Item = Segment> + '_ {
        self.door_leaves(k).map(|(_, s)| s)
    }

    /// [`Sim::doors`] with the index of each leaf's car, in the same order.
    pub fn door_leaves(&self, k: usize) -> impl Iterator<Item = (usize, Segment)> + '_ {
        let f = &self.world.floors[k];
        self.world.cars.iter().enumerate().filter(move |(_, c)| c.floors.contains(&k)).flat_map(move |(ci, c)| {
            let [p, q] = c.door(k).ends;
            let [l, r] = self.door_gap(ci, k);
            let polished = self.world.spec.elevators[c.bank].mirror;
            let seg = move |a, b| Segment { a, b, z0: f.z0, z1: f.z1, mirror_from: f64::INFINITY, polished };
            let shut = 0.5 * (1.0 - self.elevators.door_on(ci, k)) > 1e-3;
            shut.then(|| [(ci, seg(p, l)), (ci, seg(r, q))]).into_iter().flatten()
        })
    }

    /// The opening between car `ci`'s two landing door leaves on floor `k` now (a point
    /// twice at the doorway's centre when they are shut).
    pub fn door_gap(&self, ci: usize, k: usize) -> [[f64; 2]; 2] {
        let [p, q] = self.world.cars[ci].door(k).ends;
        let half = 0.5 * (1.0 - self.elevators.door_on(ci, k));
        [
            [p[0] + (q[0] - p[0]) * half, p[1] + (q[1] - p[1]) * half],
            [q[0] - (q[0] - p[0]) * half, q[1] - (q[1] - p[1]) * half],
        ]
    }

    /// The scene of floor `k` now: its geometry, landing doors and the people on it.
    pub fn scene(&self, k: usize) -> Scene<'_> {
        let f = &self.world.floors[k];
        let dynamic = self.doors(k).collect();
        let sp = &self.world.spec.people;
        let people = self
            .people
            .iter()
            .filter(|p| p.floor == k)
            .map(|p| Cylinder { c: p.position, r: sp.radius_m, z0: f.z0, z1: f.z0 + sp.height_m })
            .collect();
        let body = self.robot.as_ref().filter(|r| r.floor == k).map(|r| r.pose);
        Scene { floor: f, dynamic, people, body }
    }

    /// A 3D LiDAR revolution that ended now (the robot's motion during it included).
    pub fn lidar_scan(&mut self, model: &LidarModel) -> Result<LidarScan> {
        let r = self.robot.as_ref().ok_or_else(|| Error::Request("no robot placed".into()))?;
        let sweep = model.sweep_s();
        let t0 = self.time - sweep;
        let hist: Vec<(f64, [f64; 3])> = r.history.iter().copied().collect();
        let (mx, my) = (model.mount_x, model.mount_y);
        // The base's pose at the firing time, moved to the sensor by its mount.
        let pose_at = move |dt: f64| {
            let [x, y, yaw] = interpolate(&hist, t0 + dt);
            let (s, c) = yaw.sin_cos();
            [x + c * mx - s * my, y + s * mx + c * my, yaw]
        };
        self.scans += 1;
        if self.lidar_covered {
            return Ok(LidarScan { stamp: t0, ..LidarScan::default() });
        }
        let key = crate::rng::mix(self.world.spec.seed ^ (self.scans << 32));
        let z = self.world.floors[r.floor].z0;
        let scene = self.scene(r.floor);
        let mut scan = cast_lidar(model, &scene, &pose_at, z, key);
        scan.stamp = t0;
        Ok(scan)
    }

    /// A planar scan from the robot's `model` scanner now.
    pub fn laser_scan(&mut self, model: &LaserModel) -> Result<LaserScan> {
        let r = self.robot.as_ref().ok_or_else(|| Error::Request("no robot placed".into()))?;
        self.scans += 1;
        let key = crate::rng::mix(self.world.spec.seed ^ (self.scans << 32) ^ 0x1A5E);
        let (pose, z) = (r.pose, self.world.floors[r.floor].z0);
        Ok(cast_laser(model, &self.scene(r.floor), pose, z, key))
    }

    /// An image from the robot's `model` camera now, with its true label mask.
    pub fn camera_image(&mut self, model: &CameraModel) -> Result<CameraImage> {
        let r = self.robot.as_ref().ok_or_else(|| Error::Request("no robot placed".into()))?;
        let (pose, k) = (r.pose, r.floor);
        self.scans += 1;
        let key = crate::rng::mix(self.world.spec.seed ^ (self.scans << 32) ^ 0xCA3E);
        let w = &self.world;
        let openings = w
            .cars
            .iter()
            .enumerate()
            .filter(|(ci, c)| c.floors.contains(&k) && self.elevators.door_on(*ci, k) > 0.02)
            .map(|(ci, _)| self.door_gap(ci, k))
            .collect();
        let dock = w.spec.dock.as_ref().filter(|d| w.spec.floor_index(&d.floor) == Some(k));
        let markers: Vec<MarkerSpec> = dock
            .map(|d| vec![d.marker_outside.clone(), d.marker_inside.clone()])
            .unwrap_or_default()
            .into_iter()
            .filter(|m| !self.covered_markers.contains(&m.id))
            .collect();
        let dark = dock.map(|d| (d.rect, d.lux_inside));
        let floor_z = w.floors[k].z0;
        let view = View::new(self.scene(k), openings, &markers, dark, pose, floor_z);
        let (pixels, labels) = crate::camera::render(model, &view, key)?;
        Ok(CameraImage { width: model.width, height: model.height, pixels, labels, stamp: self.time })
    }

    /// Advances the simulation by `dt` seconds (in steps of [`STEP_S`] with a robot,
    /// five times that without).
    pub fn step(&mut self, dt: f64) {
        let step = if self.robot.is_some() { STEP_S } else { 5.0 * STEP_S };
        let n = (dt / step).round().max(1.0) as usize;
        let h = dt / n as f64;
        for _ in 0..n {
            self.time += h;
            self.elevators.step(h);
            self.step_people(h);
            self.block_doorways();
            self.step_robot(h);
        }
    }

    /// Where a person boarding car `car` at floor `k` stands: as people do, along the
    /// walls first (the back corners, the middle of the sides, the middle of the back,
    /// the corners beside the door), at least 0.5 m from the others aboard and clear of
    /// the robot; the middle of the car, jittered, when the walls are taken.
    fn standing_spot(&mut self, car: usize, k: usize) -> [f64; 2] {
        let c = &self.world.cars[car];
        let d = c.door(k);
        let (rect, centre) = (c.rect, d.center);
        let inward = [-d.out[0], -d.out[1]];
        let side = [-inward[1], inward[0]];
        let (w, h) = (rect[2] - rect[0], rect[3] - rect[1]);
        let (depth, width) = if inward[0].abs() > 0.5 { (w, h) } else { (h, w) };
        let m = 0.35;
        let (back, lat) = (depth - m, 0.5 * width - m);
        let spots =
            [[back, lat], [back, -lat], [0.5 * depth, lat], [0.5 * depth, -lat], [back, 0.0], [m, lat], [m, -lat]];
        let taken: Vec<[f64; 2]> = self
            .people
            .iter()
            .filter(|p| matches!(p.activity, Activity::Riding { car: x, .. } if x == car))
            .map(|p| p.position)
            .collect();
        let robot = self.robot.as_ref().filter(|r| self.car_under(r.floor, r.pose) == Some(car)).map(|r| r.pose);
        let free = |p: [f64; 2]| {
            taken.iter().all(|q| (q[0] - p[0]).hypot(q[1] - p[1]) >= 0.5)
                && robot.is_none_or(|r| (r[0] - p[0]).hypot(r[1] - p[1]) >= 0.65)
        };
        let at = |u: f64, v: f64| [centre[0] + inward[0] * u + side[0] * v, centre[1] + inward[1] * u + side[1] * v];
        if let Some(p) = spots.iter().map(|s| at(s[0], s[1])).find(|&p| free(p)) {
            return p;
        }
        let jitter = [self.rng.range(-0.4, 0.4), self.rng.range(-0.4, 0.4)];
        [0.5 * (rect[0] + rect[2]) + jitter[0], 0.5 * (rect[1] + rect[3]) + jitter[1]]
    }

    /// Where person `i` leaving car `car` at floor `k` steps to: the hall node in front of
    /// the door, else beside it or a step further out, wherever the robot and the others
    /// leave room (the first of these that is free; the hall node when none is).
    fn stepping_out_spot(&self, car: usize, k: usize, i: usize) -> [f64; 2] {
        let d = self.world.cars[car].door(k);
        let side = [-d.out[1], d.out[0]];
        let pr = self.world.spec.people.radius_m;
        let at = |u: f64, v: f64| [d.center[0] + d.out[0] * u + side[0] * v, d.center[1] + d.out[1] * u + side[1] * v];
        let s = DOOR_STANDOFF_M;
        let spots = [at(s, 0.0), at(s, 0.8), at(s, -0.8), at(s + 0.7, 0.0), at(s + 0.7, 0.8), at(s + 0.7, -0.8)];
        let free = |p: [f64; 2]| {
            let robot = self.robot.as_ref().is_none_or(|r| {
                r.floor != k || (r.pose[0] - p[0]).hypot(r.pose[1] - p[1]) > r.limits.radius + pr + 0.2
            });
            let people = self.people.iter().enumerate().all(|(j, q)| {
                j == i || q.floor != k || (q.position[0] - p[0]).hypot(q.position[1] - p[1]) > 2.0 * pr + 0.05
            });
            robot && people && !self.blocked(k, p, pr, Some(i), false)
        };
        spots.iter().copied().find(|&p| free(p)).unwrap_or(spots[0])
    }

    /// People aboard car `car`.
    pub fn riders(&self, car: usize) -> usize {
        self.people.iter().filter(|p| matches!(p.activity, Activity::Riding { car: c, .. } if c == car)).count()
    }

    /// What fills car `car`, in people: its riders, and [`ROBOT_RIDERS`] for the robot
    /// when it stands inside.
    pub fn load(&self, car: usize) -> usize {
        let robot = self
            .robot
            .as_ref()
            .is_some_and(|r| r.riding == Some(car) || (self.car_under(r.floor, r.pose) == Some(car)));
        self.riders(car) + if robot { ROBOT_RIDERS } else { 0 }
    }

    /// The door sensor: a person within [`DOORWAY_M`] of an open car door's centre on that
    /// floor, or the robot's footprint across the door's line within its width, keeps the
    /// doors from closing.
    fn block_doorways(&mut self) {
        for ci in 0..self.world.cars.len() {
            let blocked = match self.elevators.floor_of(ci) {
                Some(k) if self.elevators.cars[ci].door > 0.0 => {
                    let d = self.world.cars[ci].door(k);
                    let c = d.center;
                    let robot = self.robot.as_ref().is_some_and(|r| {
                        let (dx, dy) = (r.pose[0] - c[0], r.pose[1] - c[1]);
                        let (normal, along) = (dx * d.out[0] + dy * d.out[1], -dx * d.out[1] + dy * d.out[0]);
                        r.floor == k && normal.abs() < r.limits.radius && along.abs() < 0.5 * d.width + r.limits.radius
                    });
                    robot
                        || self
                            .people
                            .iter()
                            .any(|p| p.floor == k && (p.position[0] - c[0]).hypot(p.position[1] - c[1]) < DOORWAY_M)
                }
                _ => false,
            };
            self.elevators.cars[ci].blocked = blocked;
        }
    }

    fn blocked(&self, k: usize, p: [f64; 2], radius: f64, skip_person: Option<usize>, with_people: bool) -> bool {
        if self.nearest_obstacle(k, p, radius).is_some_and(|(d, _)| d < radius) {
            return true;
        }
        if with_people {
            let pr = self.world.spec.people.radius_m;
            for (i, q) in self.people.iter().enumerate() {
                if Some(i) != skip_person && q.floor == k {
                    let d = ((q.position[0] - p[0]).powi(2) + (q.position[1] - p[1]).powi(2)).sqrt();
                    if d < radius + pr {
                        return true;
                    }
                }
            }
        }
        false
    }

    fn step_robot(&mut self, h: f64) {
        let Some(mut r) = self.robot.take() else { return };
        let l = r.limits;
        let (cv, cw) = (r.command.0.clamp(-l.v_max, l.v_max), r.command.1.clamp(-l.w_max, l.w_max));
        r.v_prev = r.v;
        r.v += (cv - r.v).clamp(-l.a_max * h, l.a_max * h);
        r.w += (cw - r.w).clamp(-l.alpha_max * h, l.alpha_max * h);
        // Riding: the car carries the robot; it arrives when the car is level at a floor.
        if let Some(car) = r.riding {
            if let Some(k) = self.elevators.floor_of(car) {
                r.floor = k;
                r.riding = None;
            }
        } else if let Some(ci) = self.car_under(r.floor, r.pose)
            && self.elevators.floor_of(ci) != Some(r.floor)
        {
            r.riding = Some(ci);
        }
        let yaw = r.pose[2] + r.w * h * 0.5;
        let next = [r.pose[0] + r.v * h * yaw.cos(), r.pose[1] + r.v * h * yaw.sin(), wrap(r.pose[2] + r.w * h)];
        // Blocked when the move ends in contact; a base already overlapping something (a
        // teleport, a person walking into it) may still move out of it.
        let contact = r.v.abs() > 1e-6
            && self.blocked(r.floor, [next[0], next[1]], l.radius, None, true)
            && !self.blocked(r.floor, [r.pose[0], r.pose[1]], l.radius, None, true);
        if contact {
            if !r.in_contact {
                r.collisions += 1;
                // What it touched: a person (the nearest within reach) or the building.
                let pr = self.world.spec.people.radius_m;
                let person = self.people.iter().any(|q| {
                    q.floor == r.floor
                        && ((q.position[0] - next[0]).powi(2) + (q.position[1] - next[1]).powi(2)).sqrt()
                            < l.radius + pr
                });
                r.contacts.push(Contact { time: self.time, floor: r.floor, position: [next[0], next[1]], person });
            }
            r.in_contact = true;
            r.v = 0.0;
            r.pose[2] = next[2];
        } else {
            r.pose = next;
            // One contact lasts until the base is clear of it by a margin (creeping
            // against a wall is not a new collision).
            r.in_contact = r.in_contact && self.blocked(r.floor, [next[0], next[1]], l.radius + 0.05, None, true);
        }
        // Odometry and IMU at their rates.
        let m = &r.odometry_model;
        let key = (self.time * 1e4) as u64;
        let vm = r.v * (1.0 + m.v_scale_error) + m.v_sigma * crate::rng::hash_normal(key ^ 0x0D0);
        let wm = r.w * (1.0 + m.w_scale_error) + m.w_sigma * crate::rng::hash_normal(key ^ 0x1D1);
        let oy = r.odom_pose[2] + wm * h * 0.5;
        r.odom_pose =
            [r.odom_pose[0] + vm * h * oy.cos(), r.odom_pose[1] + vm * h * oy.sin(), wrap(r.odom_pose[2] + wm * h)];
        if self.time + 1e-9 >= r.next_odom {
            r.odometry.push(OdometrySample { stamp: self.time, pose: r.odom_pose, v: vm, w: wm });
            r.next_odom += 1.0 / m.rate_hz;
        }
        if self.time + 1e-9 >= r.next_imu {
            let m = &r.imu_model;
            let g = r.w + m.gyro_bias + m.gyro_sigma * crate::rng::hash_normal(key ^ 0x1A1);
            // Body-frame specific force in the plane: along-track acceleration and the
            // centripetal v·ω (gravity is along z and not reported).
            let ax = (r.v - r.v_prev) / h + m.accel_bias[0] + m.accel_sigma * crate::rng::hash_normal(key ^ 0x2A2);
            let ay = r.v * r.w + m.accel_bias[1] + m.accel_sigma * crate::rng::hash_normal(key ^ 0x3A3);
            r.imu.push(ImuSample { stamp: self.time, gyro_z: g, accel: [ax, ay] });
            r.next_imu += 1.0 / r.imu_model.rate_hz;
        }
        r.history.push_back((self.time, r.pose));
        while r.history.len() > 2 && r.history[1].0 < self.time - 0.5 {
            r.history.pop_front();
        }
        self.robot = Some(r);
    }

    /// The nearest wall, box or shut door of floor `k` within `reach` of `p`: its distance
    /// and the unit direction from it to `p`.
    pub fn nearest_obstacle(&self, k: usize, p: [f64; 2], reach: f64) -> Option<(f64, [f64; 2])> {
        let f = &self.world.floors[k];
        let g = &f.grid;
        let cells = ((reach / CELL_M).ceil() as usize) + 1;
        let [ci, cj] = g.cell(p);
        let mut best: Option<(f64, [f64; 2])> = None;
        let mut consider = |q: [f64; 2]| {
            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
            if d <= reach && best.is_none_or(|b| d < b.0) {
                let dir = if d > 1e-9 { [(p[0] - q[0]) / d, (p[1] - q[1]) / d] } else { [0.0, 0.0] };
                best = Some((d, dir));
            }
        };
        let closest = |a: [f64; 2], b: [f64; 2]| project_on_segment(p, a, b).1;
        for j in cj.saturating_sub(cells)..=(cj + cells).min(g.dims[1] - 1) {
            for i in ci.saturating_sub(cells)..=(ci + cells).min(g.dims[0] - 1) {
                for &id in g.items(i, j) {
                    if id >= crate::world::BOX_BASE {
                        let b = &f.boxes[(id - crate::world::BOX_BASE) as usize];
                        if b.max[2] - f.z0 > 0.05 {
                            consider([p[0].clamp(b.min[0], b.max[0]), p[1].clamp(b.min[1], b.max[1])]);
                        }
                    } else {
                        let s = &f.segments[id as usize];
                        consider(closest(s.a, s.b));
                    }
                }
            }
        }
        for s in self.doors(k) {
            consider(closest(s.a, s.b));
        }
        best
    }

    /// The car whose interior holds `pose` on floor `k`.
    pub fn car_under(&self, k: usize, pose: [f64; 3]) -> Option<usize> {
        self.world.cars.iter().position(|c| {
            c.floors.contains(&k)
                && pose[0] > c.rect[0]
                && pose[0] < c.rect[2]
                && pose[1] > c.rect[1]
                && pose[1] < c.rect[3]
        })
    }
}

fn inside(r: &[f64; 4], p: [f64; 2]) -> bool {
    p[0] > r[0] && p[0] < r[2] && p[1] > r[1] && p[1] < r[3]
}

/// Linear interpolation of a pose history at time `t` (clamped at its ends).
fn interpolate(hist: &[(f64, [f64; 3])], t: f64) -> [f64; 3] {
    match hist.iter().position(|(ti, _)| *ti >= t) {
        None => hist.last().map_or([0.0; 3], |h| h.1),
        Some(0) => hist[0].1,
        Some(i) => {
            let (t0, a) = hist[i - 1];
            let (t1, b) = hist[i];
            let f = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
            [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * wrap(b[2] - a[2])]
        }
    }
}
