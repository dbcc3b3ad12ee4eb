//! Simulated drives for `storey demo` and `storey localize`: a [`Drive`] couples the
//! simulator (truth, sensors) with a [`Localizer`] on a surveyed map bundle and a simple
//! pure-pursuit follower that steers by the **estimate**, slows where its front laser sees
//! something near the way ahead, stops for anything in its way, and rides elevators by
//! being moved between floors at the car (the task-planning issue replaces that with the
//! real boarding).

use anyhow::{Context, Result, anyhow, bail};
use nalgebra::{Isometry3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use std::path::Path;
use storey_localize::{Confidence, Event, Localizer, LocalizerOptions, ScanInput, StageTimes};
use storey_map::{Bundle, FloorId, Graph};
use storey_plan::{Leg, Planner, PlannerOptions};
use storey_sim::{LaserModel, LidarModel, Sim};

/// Drive settings.
#[derive(Clone, Debug)]
pub struct DriveOptions {
    /// The 3D LiDAR.
    pub lidar: LidarModel,
    /// Cruise speed (m/s).
    pub speed_mps: f64,
    /// Pure-pursuit look-ahead (m).
    pub lookahead_m: f64,
    /// Localizer settings.
    pub localizer: LocalizerOptions,
    /// Feed wheel odometry to the localizer (as its odometry guess and for deskewing).
    pub wheel_odometry: bool,
    /// Cycles (0.1 s) allowed per metre of path before a leg counts as stuck.
    pub patience_cycles_per_m: f64,
    /// Feed the gyro to the localizer (the rotation of its deskew).
    pub use_imu: bool,
    /// Speed cap (m/s) while the front laser sees something within [`SLOW_ZONE`] of the
    /// way ahead (0: stop there; the cruise speed or more: no slowdown).
    pub slow_mps: f64,
}

/// The slowdown zone, base frame: up to `.0` m ahead and `.1` m either side of the centre
/// line (the base is 0.6 m wide; people crossing a corridor come within it first).
pub const SLOW_ZONE: [f64; 2] = [2.5, 0.75];

impl Default for DriveOptions {
    fn default() -> Self {
        DriveOptions {
            lidar: LidarModel::os1_64(1024),
            speed_mps: 1.0,
            lookahead_m: 0.9,
            localizer: LocalizerOptions::default(),
            wheel_odometry: true,
            patience_cycles_per_m: 60.0,
            use_imu: true,
            slow_mps: 0.35,
        }
    }
}

/// One localized scan with its truth.
#[derive(Clone, Debug)]
pub struct Sample {
    /// Simulation time of the sweep's start (s).
    pub time: f64,
    /// Floor index.
    pub floor: usize,
    /// True sensor pose `[x, y, yaw]` in the floor's map frame.
    pub truth: [f64; 3],
    /// Estimated pose, same frame.
    pub estimate: [f64; 3],
    /// Position error (m).
    pub err_m: f64,
    /// Yaw error (degrees, absolute).
    pub yaw_err_deg: f64,
    /// Registration accepted.
    pub accepted: bool,
    /// High confidence.
    pub high_confidence: bool,
    /// Lost at this scan.
    pub lost: bool,
    /// Events of this scan.
    pub events: Vec<Event>,
    /// Stage times (ms).
    pub times: StageTimes,
    /// Sensor cast time (ms; simulator cost, not the robot's).
    pub sim_ms: f64,
}

/// A simulated robot on a surveyed building.
pub struct Drive {
    /// The simulator.
    pub sim: Sim,
    /// The localizer.
    pub loc: Localizer,
    /// The map's graph (floor frames).
    pub graph: Graph,
    /// Routes on the map.
    pub planner: Planner,
    /// Settings.
    pub options: DriveOptions,
    /// Every localized scan.
    pub samples: Vec<Sample>,
    /// True distance driven per floor (m).
    pub distance_m: Vec<f64>,
    truth_t_b_m: Vec<Isometry3<f64>>,
    last_odom: Option<[f64; 3]>,
    front: LaserModel,
    rear: LaserModel,
    /// Print every scan on stderr (`STOREY_TRACE` set).
    pub trace: bool,
    /// Elevator rides so far.
    pub rides: usize,
}

fn planar(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw))
}

fn xy_yaw(t: &Isometry3<f64>) -> [f64; 3] {
    let (_, _, yaw) = t.rotation.euler_angles();
    [t.translation.vector.x, t.translation.vector.y, yaw]
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// The true `T_B←M_k` of each floor from a survey's `truth.json`.
pub fn read_truth(dir: &Path) -> Result<Vec<(String, Isometry3<f64>)>> {
    let path = dir.join("truth.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let floors = v["floors"].as_array().ok_or_else(|| anyhow!("{}: no `floors` array", path.display()))?;
    floors
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let name = f["name"].as_str().ok_or_else(|| anyhow!("{}: floors[{i}] has no name", path.display()))?;
            let m: [[f64; 4]; 4] = serde_json::from_value(f["T_B_M"].clone())
                .with_context(|| format!("{}: floors[{i}].T_B_M is not a 4x4 array", path.display()))?;
            let h = Matrix4::from_fn(|r, c| m[r][c]);
            let rot = Rotation3::from_matrix(&h.fixed_view::<3, 3>(0, 0).into_owned());
            Ok((name.to_owned(), Isometry3::from_parts(Translation3::new(h[(0, 3)], h[(1, 3)], h[(2, 3)]), rot.into())))
        })
        .collect()
}

impl Drive {
    /// A drive in `sim` on the surveyed, stacked bundle `map` (with its `truth.json`).
    pub fn new(sim: Sim, map: &Path, options: DriveOptions) -> Result<Drive> {
        let bundle = Bundle::load(map).with_context(|| format!("loading the map {}", map.display()))?;
        let loc = Localizer::from_bundle(&bundle, options.localizer.clone())?;
        let truth = read_truth(map)?;
        let mut truth_t_b_m = Vec::new();
        for (k, f) in sim.world.floors.iter().enumerate() {
            let t = truth
                .iter()
                .find(|(n, _)| n == &f.name)
                .ok_or_else(|| anyhow!("truth.json has no floor {}", f.name))?;
            if loc.floor_index(&f.name) != Some(k) || bundle.graph.floor(&f.name) != Some(FloorId(k as u16)) {
                bail!("the map's floors do not match the building's (floor {} is not number {} in both)", f.name, k);
            }
            truth_t_b_m.push(t.1);
        }
        let planner =
            Planner::new(bundle.graph.clone(), &PlannerOptions { speed_mps: options.speed_mps, ..Default::default() });
        let n = sim.world.floors.len();
        Ok(Drive {
            sim,
            loc,
            graph: bundle.graph,
            planner,
            options,
            samples: Vec::new(),
            distance_m: vec![0.0; n],
            truth_t_b_m,
            last_odom: None,
            front: LaserModel::front(),
            rear: LaserModel::rear(),
            trace: std::env::var_os("STOREY_TRACE").is_some(),
            rides: 0,
        })
    }

    /// The robot's true sensor pose in floor `k`'s map frame.
    pub fn truth_in_map(&self) -> Result<(usize, [f64; 3])> {
        let r = self.sim.robot.as_ref().ok_or_else(|| anyhow!("no robot placed"))?;
        let f = &self.sim.world.floors[r.floor];
        let b = planar(r.pose[0], r.pose[1], f.z0 + self.options.lidar.mount_z, r.pose[2]);
        Ok((r.floor, xy_yaw(&(self.truth_t_b_m[r.floor].inverse() * b))))
    }

    /// Places the robot at base node `name` (true pose from the simulator's own graph,
    /// facing `yaw`) and initialises the localizer from the map node of that name with no
    /// yaw prior (a search over yaw).
    pub fn start_at(&mut self, name: &str, yaw: f64) -> Result<()> {
        let truth_node = self.sim.planner.find(name).with_context(|| format!("node {name} in the building"))?;
        let n = &self.sim.graph.nodes[truth_node];
        let floor = n.floor.0 as usize;
        let pos = n.position;
        let fname = self.sim.world.floors[floor].name.clone();
        self.sim.place_robot(&fname, [pos[0], pos[1], yaw])?;
        let map_node = self.planner.find(name).with_context(|| format!("node {name} in the map"))?;
        let prior = self.graph.nodes[map_node].position;
        self.sim.step(0.1);
        let scan = self.sim.lidar_scan(&self.options.lidar)?;
        let input =
            ScanInput { stamp: scan.stamp, points: &scan.points, t: Some(&scan.t), odometry: None, gyro_z: None };
        let z = self.options.lidar.mount_z;
        if !self.loc.initialize(floor, &input, prior, z, None, 1.5)? {
            bail!("could not initialise the localizer at {name} (no pose within 1.5 m of the map node fits the scan)");
        }
        self.last_odom = self.sim.take_odometry().last().map(|o| o.pose);
        Ok(())
    }

    /// One 0.1 s cycle: command, simulate, scan, localize, measure.
    pub fn cycle(&mut self, v: f64, w: f64) -> Result<&Sample> {
        let (floor, truth) = self.truth_in_map()?;
        let before = self.sim.robot.as_ref().map(|r| r.pose).unwrap_or_default();
        self.sim.command(v, w);
        self.sim.step(0.1);
        let after = self.sim.robot.as_ref().map(|r| r.pose).unwrap_or_default();
        self.distance_m[floor] += ((after[0] - before[0]).powi(2) + (after[1] - before[1]).powi(2)).sqrt();
        let t = std::time::Instant::now();
        let scan = self.sim.lidar_scan(&self.options.lidar)?;
        let sim_ms = t.elapsed().as_secs_f64() * 1e3;
        let odom = self.sim.take_odometry().last().map(|o| o.pose);
        // The gyro's mean rate over the sweep (with its bias: the robot's IMU as it reads).
        let imu = self.sim.take_imu();
        let gyro_z = (self.options.use_imu && !imu.is_empty())
            .then(|| imu.iter().map(|m| m.gyro_z).sum::<f64>() / imu.len() as f64);
        let delta = match (self.last_odom, odom) {
            (Some(a), Some(b)) if self.options.wheel_odometry => {
                Some(planar(a[0], a[1], 0.0, a[2]).inverse() * planar(b[0], b[1], 0.0, b[2]))
            }
            _ => None,
        };
        if odom.is_some() {
            self.last_odom = odom;
        }
        let input = ScanInput { stamp: scan.stamp, points: &scan.points, t: Some(&scan.t), odometry: delta, gyro_z };
        let est = self.loc.update(&input);
        let e = xy_yaw(&est.pose);
        let err_m = ((e[0] - truth[0]).powi(2) + (e[1] - truth[1]).powi(2)).sqrt();
        self.samples.push(Sample {
            time: scan.stamp,
            floor,
            truth,
            estimate: e,
            err_m,
            yaw_err_deg: wrap(e[2] - truth[2]).abs().to_degrees(),
            accepted: est.accepted,
            high_confidence: est.confidence == Confidence::High,
            lost: est.lost,
            events: est.events.clone(),
            times: est.times,
            sim_ms,
        });
        let s = self.samples.last().expect("just pushed");
        if self.trace {
            eprintln!(
                "t {:7.1} f {} v {v:4.2} w {w:5.2} truth ({:7.2},{:7.2},{:6.1}) est ({:7.2},{:7.2},{:6.1}) err {:.3} acc {} ov {:.2} lost {} {:.0} ms {:?}",
                s.time,
                s.floor,
                s.truth[0],
                s.truth[1],
                s.truth[2].to_degrees(),
                s.estimate[0],
                s.estimate[1],
                s.estimate[2].to_degrees(),
                s.err_m,
                s.accepted,
                est.overlap,
                s.lost,
                s.times.total(),
                s.events
            );
        }
        Ok(s)
    }

    /// What the front laser sees ahead of the base, `to_goal` metres from the goal (which
    /// may lie just before a wall or a door: nothing beyond it counts): `.0`, something
    /// within its stopping box (people in the way), up to 1.1 m ahead of the base centre;
    /// `.1`, something within [`SLOW_ZONE`] of the way ahead (someone about to cross it or
    /// coming the other way, a door jamb).
    fn ahead(&mut self, to_goal: f64) -> Result<(bool, bool)> {
        let reach = (to_goal + 0.35).min(1.1);
        let slow_reach = SLOW_ZONE[0].min(to_goal + 0.35);
        let scan = self.sim.laser_scan(&self.front)?;
        let mount = self.front.mount[0];
        // Base frame: the laser's points moved by its mount.
        let pts: Vec<[f64; 2]> = scan.points().into_iter().map(|p| [p[0] + mount, p[1]]).collect();
        let in_box = |p: &&[f64; 2]| p[0] > 0.3 && p[0] < reach && p[1].abs() < 0.38;
        let blocked = pts.iter().any(|p| in_box(&p));
        let near = pts.iter().any(|p| p[0] > 0.0 && p[0] < slow_reach && p[1].abs() < SLOW_ZONE[1]);
        if self.trace && blocked {
            let hit: Vec<_> = pts.iter().filter(in_box).take(3).collect();
            let r = self.sim.robot.as_ref().map(|r| (r.floor, r.pose));
            let near: Vec<_> = self
                .sim
                .people
                .iter()
                .filter(|p| Some(p.floor) == r.map(|r| r.0))
                .map(|p| (p.position, p.activity.clone()))
                .collect();
            eprintln!("blocked: robot {r:?} sees {hit:?}; people {near:?}");
        }
        Ok((blocked, near))
    }

    /// Nothing within 0.7 m behind the base (rear laser), in its width.
    fn clear_behind(&mut self) -> Result<bool> {
        let scan = self.sim.laser_scan(&self.rear)?;
        let mount = -self.rear.mount[0];
        Ok(!scan.points().iter().any(|p| {
            let x = p[0] + mount;
            x > 0.3 && x < 0.7 && p[1].abs() < 0.38
        }))
    }

    /// Follows `path` (floor frame) by pure pursuit on the estimate until within 0.2 m of
    /// its end.
    pub fn follow(&mut self, path: &[[f64; 2]]) -> Result<()> {
        let Some(&goal) = path.last() else { return Ok(()) };
        let length: f64 =
            path.windows(2).map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt()).sum();
        let budget = (length * self.options.patience_cycles_per_m) as usize + 600;
        let mut idx = 0usize;
        let mut waited = 0usize;
        let mut backing = 0usize;
        for _ in 0..budget {
            let e = xy_yaw(&self.loc.pose());
            let d = |p: [f64; 2]| ((p[0] - e[0]).powi(2) + (p[1] - e[1]).powi(2)).sqrt();
            if d(goal) < 0.2 {
                return Ok(());
            }
            // Progress: the nearest point a little ahead of the last one.
            let hi = (idx + 30).min(path.len());
            if let Some(j) = (idx..hi).min_by(|&a, &b| d(path[a]).total_cmp(&d(path[b]))) {
                idx = j;
            }
            let target = path[idx..].iter().copied().find(|&p| d(p) >= self.options.lookahead_m).unwrap_or(goal);
            let (s, c) = e[2].sin_cos();
            let (dx, dy) = (target[0] - e[0], target[1] - e[1]);
            let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
            let alpha = ly.atan2(lx);
            let (mut v, mut w) = if alpha.abs() > 0.9 {
                (0.0, (1.5 * alpha).clamp(-1.0, 1.0))
            } else {
                let l2 = (lx * lx + ly * ly).max(1e-6);
                let v = self.options.speed_mps * (1.0 - 0.6 * alpha.abs()).max(0.3);
                let v = v.min(0.25 + 0.8 * d(goal));
                (v, v * 2.0 * ly / l2)
            };
            if self.loc.is_lost() {
                (v, w) = (0.0, 0.0);
            } else if backing > 0 {
                // Recovery (as Nav2's back-up behaviour): give way to whoever stands in
                // front, if the rear laser sees the way back clear.
                backing -= 1;
                (v, w) = if self.clear_behind()? { (-0.2, 0.0) } else { (0.0, 0.0) };
            } else if v > 0.0 {
                let (blocked, near) = self.ahead(d(goal))?;
                if blocked {
                    (v, w) = (0.0, 0.0);
                    waited += 1;
                    if waited >= 30 {
                        waited = 0;
                        backing = 10;
                    }
                } else {
                    waited = 0;
                    let slow = self.options.slow_mps.max(0.0);
                    if near && v > slow {
                        // As Nav2's collision monitor slows in its slowdown zone: at this
                        // speed the base stops within a few centimetres.
                        (v, w) = (slow, w * slow / v);
                    }
                }
            } else {
                waited = 0;
            }
            self.cycle(v, w)?;
        }
        let e = xy_yaw(&self.loc.pose());
        bail!(
            "stuck: {:.1} m from the end of a {:.1} m path after {budget} cycles",
            ((goal[0] - e[0]).powi(2) + (goal[1] - e[1]).powi(2)).sqrt(),
            length
        )
    }

    /// Rides car `car` (name) from the current floor to `to`: the robot is moved to the
    /// same place on floor `to` (the car's hall), and the localizer is put on floor `to` at
    /// its estimate carried through the building frame.
    pub fn ride(&mut self, to: usize) -> Result<()> {
        // Come to a stop at the hall first (the car does not take a moving robot).
        for _ in 0..30 {
            if self.sim.robot.as_ref().is_some_and(|r| r.v.abs() < 1e-3 && r.w.abs() < 1e-3) {
                break;
            }
            self.cycle(0.0, 0.0)?;
        }
        let r = self.sim.robot.as_ref().ok_or_else(|| anyhow!("no robot"))?;
        let (from, pose) = (r.floor, r.pose);
        self.sim.teleport_robot(to, pose);
        self.rides += 1;
        let carried = self.loc.carry(from, to, &self.loc.pose())?;
        self.loc.set_floor(to, carried)?;
        // Wheel odometry goes on across the ride (it measured no motion in the car).
        self.last_odom = self.sim.take_odometry().last().map(|o| o.pose).or(self.last_odom);
        // Ten scans standing at the hall: the localizer converges before driving on.
        for _ in 0..10 {
            self.cycle(0.0, 0.0)?;
        }
        Ok(())
    }

    /// Drives to base node `to` (a room number, `dock`, a node name) on any floor.
    pub fn go_to(&mut self, to: &str) -> Result<()> {
        let goal = self.planner.find(to).with_context(|| format!("destination {to}"))?;
        for _ in 0..self.sim.world.floors.len() * 2 + 2 {
            let floor = self.loc.floor();
            let e = xy_yaw(&self.loc.pose());
            let route = self.planner.route_from_pose(FloorId(floor as u16), [e[0], e[1]], 3.0, goal)?;
            let mut legs = route.legs.iter();
            let Some(Leg::Floor { path, .. }) = legs.next() else { bail!("route to {to} does not start on the floor") };
            match legs.next() {
                None => return self.follow(path),
                Some(Leg::Elevator { entry, to: to_floor, .. }) => {
                    let car = self.graph.nodes[*entry].name.clone().unwrap_or_default();
                    let car = car.split('@').next().unwrap_or_default().to_owned();
                    let fname = &self.sim.world.floors[floor].name;
                    let hall = self
                        .planner
                        .find(&format!("{car}-hall@{fname}"))
                        .with_context(|| format!("the hall node of car {car} on floor {fname}"))?;
                    let hp = self.graph.nodes[hall].position;
                    let cut = (0..path.len())
                        .min_by(|&a, &b| {
                            let da = (path[a][0] - hp[0]).powi(2) + (path[a][1] - hp[1]).powi(2);
                            let db = (path[b][0] - hp[0]).powi(2) + (path[b][1] - hp[1]).powi(2);
                            da.total_cmp(&db)
                        })
                        .unwrap_or(0);
                    self.follow(&path[..=cut])?;
                    self.ride(to_floor.0 as usize)?;
                }
                Some(Leg::Floor { .. }) => bail!("route to {to} has two floor legs in a row"),
            }
        }
        bail!("did not reach {to}")
    }
}

/// Error statistics of a set of samples.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ErrorStats {
    /// Scans.
    pub scans: usize,
    /// Mean position error (m).
    pub mean_m: f64,
    /// Largest (m).
    pub max_m: f64,
    /// Root mean square (m).
    pub rms_m: f64,
    /// Mean yaw error (degrees).
    pub yaw_mean_deg: f64,
    /// Rejected registrations.
    pub failures: usize,
    /// Recoveries from lost.
    pub recoveries: usize,
    /// Scans while lost.
    pub lost_scans: usize,
}

/// Statistics over `samples`.
pub fn stats<'a>(samples: impl Iterator<Item = &'a Sample>) -> ErrorStats {
    let mut s = ErrorStats::default();
    let (mut sum, mut sq, mut yaw) = (0.0, 0.0, 0.0);
    for x in samples {
        s.scans += 1;
        sum += x.err_m;
        sq += x.err_m * x.err_m;
        yaw += x.yaw_err_deg;
        s.max_m = s.max_m.max(x.err_m);
        s.failures += x.events.iter().filter(|e| matches!(e, Event::Rejected(_) | Event::BadScan(_))).count();
        s.recoveries += x.events.iter().filter(|e| matches!(e, Event::Recovered)).count();
        s.lost_scans += x.lost as usize;
    }
    if s.scans > 0 {
        let n = s.scans as f64;
        (s.mean_m, s.rms_m, s.yaw_mean_deg) = (sum / n, (sq / n).sqrt(), yaw / n);
    }
    s
}
