//! Scenes for the local planner (the seed paper's Fig. 15): boarding an elevator car from
//! the front and from 45° either side, with or without a person inside; leaving it in
//! reverse, alone or while a person leaves; and a corridor with three people walking.
//! The controller ([`storey_task::TebController`] or [`storey_task::PurePursuit`]) gets
//! the simulator's two lasers and the base's pose and nothing else; the scene measures
//! it from outside: contacts, clearance, time, the goal error, the commands it gave.

use anyhow::{Context, Result, anyhow, bail};
use std::time::Instant;
use storey_plan::teb::{Band, densify};
use storey_sim::{BuildingSpec, LaserModel, Sim};
use storey_task::{Controller, ControllerKind, LocalContext, PurePursuit, RobotConfig, Stop, TebController, Velocity};

/// A scene of [`run`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scene {
    /// Fig. 15 (a): into the car from 1.3 m in front of its door.
    BoardFront,
    /// Fig. 15 (b): from 45° to the left of the door's axis.
    BoardLeft,
    /// Fig. 15 (c): from 45° to the right.
    BoardRight,
    /// Fig. 15 (f)-(g): out of the car in reverse.
    Exit,
    /// Fig. 15 (h): out in reverse while a person leaves too.
    ExitWithPerson,
    /// A corridor (building B, from outside 305 to the room of its floor farthest from
    /// it) with three people walking it the other way.
    Corridor,
}

impl std::str::FromStr for Scene {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Scene> {
        Ok(match s {
            "board-front" => Scene::BoardFront,
            "board-left" => Scene::BoardLeft,
            "board-right" => Scene::BoardRight,
            "exit" => Scene::Exit,
            "exit-with-person" => Scene::ExitWithPerson,
            "corridor" => Scene::Corridor,
            _ => bail!("unknown scene `{s}`: board-front, board-left, board-right, exit, exit-with-person or corridor"),
        })
    }
}

/// How a scene is set.
#[derive(Clone, Debug)]
pub struct SceneSetup {
    /// Jitters the start (±0.1 m, ±5°) and the people (±0.1 m) reproducibly.
    pub seed: u64,
    /// A person standing in the car's back corner (boarding scenes).
    pub person_inside: bool,
    /// No people at all (the corridor's free-run reference).
    pub empty: bool,
    /// The robot: its controller and base.
    pub robot: RobotConfig,
    /// Give up after this long (s).
    pub limit_s: f64,
}

impl Default for SceneSetup {
    fn default() -> Self {
        SceneSetup { seed: 0, person_inside: false, empty: false, robot: RobotConfig::default(), limit_s: 90.0 }
    }
}

/// What one band looked like at one step, for drawing.
#[derive(Clone, Debug)]
pub struct Snapshot {
    /// Time (s).
    pub t_s: f64,
    /// The base's pose.
    pub pose: [f64; 3],
    /// The bands (the driving one first; building frame).
    pub bands: Vec<Band>,
    /// The lasers' returns (building frame).
    pub returns: Vec<[f64; 2]>,
}

/// What a scene measured.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// Reached the goal within 0.2 m, without contact.
    pub success: bool,
    /// Contacts the simulator recorded (walls, doors, people).
    pub collisions: usize,
    /// Each of them: when, where, with whom.
    pub contacts: Vec<storey_sim::Contact>,
    /// Least distance between the base's outline (the simulator's disc) and anything (m).
    pub min_clearance_m: f64,
    /// Time until the goal was reached, or the limit (s).
    pub time_s: f64,
    /// Distance from the goal at the end (m).
    pub goal_err_m: f64,
    /// Controller time per step (ms).
    pub cycle_ms: Vec<f64>,
    /// Commands the simulator received, per step `(v, ω)`.
    pub commands: Vec<[f64; 2]>,
    /// The base's true poses, per step.
    pub trajectory: Vec<[f64; 3]>,
    /// The goal (building frame).
    pub goal: [f64; 2],
    /// The floor index.
    pub floor: usize,
    /// Every 10th step's bands and returns.
    pub snapshots: Vec<Snapshot>,
}

/// A reproducible jitter in [-1, 1) for draw `k` of `seed` (the simulator's SplitMix64 hash).
fn jitter(seed: u64, k: u64) -> f64 {
    // `hash_uniform` mixes `x + γ`: subtracting γ keeps the draws of `seed·γ + k·c`.
    let key = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(k.wrapping_mul(0xBF58_476D_1CE4_E5B9));
    storey_sim::rng::hash_uniform(key.wrapping_sub(0x9E37_79B9_7F4A_7C15)) * 2.0 - 1.0
}

/// Sets the scene up.
/// A scene ready to drive: the simulator, the route, and whether it is driven in reverse.
struct Staged {
    sim: Sim,
    path: Vec<[f64; 2]>,
    reverse: bool,
}

fn setup(spec: &BuildingSpec, scene: Scene, s: &SceneSetup) -> Result<Staged> {
    let mut sim = Sim::new(spec.clone());
    sim.people.clear();
    let j = |k: u64| jitter(s.seed, k);
    if scene == Scene::Corridor {
        let floor =
            sim.world.spec.floor_index("3").ok_or_else(|| anyhow!("the corridor scene needs a floor named 3"))?;
        // From 305 to the room on its floor farthest from it: the length of the corridor.
        let a = sim.planner.find("305")?;
        let from = sim.graph.nodes[a].position;
        let b = sim
            .graph
            .nodes
            .iter()
            .enumerate()
            .filter(|(_, q)| q.floor.0 as usize == floor && matches!(q.kind, storey_map::NodeKind::Destination { .. }))
            .max_by(|x, y| {
                let d = |q: &storey_map::Node| (q.position[0] - from[0]).hypot(q.position[1] - from[1]);
                d(x.1).total_cmp(&d(y.1))
            })
            .map(|(i, _)| i)
            .context("no rooms on floor 3")?;
        let route = sim.planner.route(a, b)?;
        let path: Vec<[f64; 2]> = route
            .legs
            .iter()
            .flat_map(|l| match l {
                storey_plan::Leg::Floor { path, .. } => path.clone(),
                _ => Vec::new(),
            })
            .collect();
        // The robot starts out of 305's doorway, in the corridor: the route from where it
        // has gone `OUT_OF_ROOM_M` along.
        const OUT_OF_ROOM_M: f64 = 2.5;
        let mut along = 0.0;
        let cut = path
            .windows(2)
            .position(|w| {
                along += (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
                along >= OUT_OF_ROOM_M
            })
            .map_or(0, |i| i + 1);
        let path = path[cut..].to_vec();
        if path.len() < 2 {
            bail!("no corridor route from 305 in this building");
        }
        let d = [path[1][0] - path[0][0], path[1][1] - path[0][1]];
        let start = [path[0][0], path[0][1], d[1].atan2(d[0])];
        if !s.empty {
            // Three people coming the other way, from the far end, three quarters and
            // half way along, bound for the room just beyond the robot's start (farther
            // from the goal than 305 is, nearest 305): nobody walks ahead of it setting
            // the pace.
            let n = path.len();
            let (start_p, end) = (path[0], path[n - 1]);
            let d = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
            let far = sim
                .graph
                .nodes
                .iter()
                .filter_map(|q| match &q.kind {
                    storey_map::NodeKind::Destination { room }
                        if q.floor.0 as usize == floor && d(q.position, end) > d(start_p, end) + 1.0 =>
                    {
                        Some((room.clone(), d(q.position, start_p)))
                    }
                    _ => None,
                })
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(room, _)| room)
                .context("no room beyond 305 on floor 3")?;
            for (k, (at, to)) in
                [(path[n - 1], &far), (path[3 * n / 4], &far), (path[n / 2], &far)].into_iter().enumerate()
            {
                let p = sim.add_person(floor, [at[0] + 0.1 * j(10 + k as u64), at[1] + 0.1 * j(20 + k as u64)]);
                sim.send_person(p, to)?;
            }
        }
        sim.place_robot("3", start)?;
        return Ok(Staged { sim, path, reverse: false });
    }
    let floor_name = sim.world.spec.floors.first().map(|f| f.name.clone()).context("a building without floors")?;
    let car = sim.world.cars.iter().position(|c| c.floors.contains(&0)).context("no car stops on the first floor")?;
    let (rect, door) = (sim.world.cars[car].rect, *sim.world.cars[car].door(0));
    let centre = [(rect[0] + rect[2]) / 2.0, (rect[1] + rect[3]) / 2.0];
    let out = door.out;
    let at = |d: f64| [door.center[0] + out[0] * d, door.center[1] + out[1] * d];
    let into = (-out[1]).atan2(-out[0]);
    // A person in the car's back corner, on the left seen from the door.
    let left = [-out[1], out[0]];
    let corner = [
        centre[0] - out[0] * 0.5 + left[0] * 0.6 + 0.05 * j(30),
        centre[1] - out[1] * 0.5 + left[1] * 0.6 + 0.05 * j(31),
    ];
    let inside = if s.person_inside || scene == Scene::ExitWithPerson {
        // The goal moves away from them.
        [centre[0] - left[0] * 0.25, centre[1] - left[1] * 0.25]
    } else {
        centre
    };
    let (start, path, reverse) = match scene {
        Scene::BoardFront | Scene::BoardLeft | Scene::BoardRight => {
            let side = match scene {
                Scene::BoardLeft => 1.0,
                Scene::BoardRight => -1.0,
                _ => 0.0,
            };
            let a = side * std::f64::consts::FRAC_PI_4;
            let dir = [out[0] * a.cos() - out[1] * a.sin(), out[0] * a.sin() + out[1] * a.cos()];
            let p = [door.center[0] + dir[0] * 1.4 + 0.1 * j(1), door.center[1] + dir[1] * 1.4 + 0.1 * j(2)];
            let face = (door.center[1] + out[1] * 0.6 - p[1]).atan2(door.center[0] + out[0] * 0.6 - p[0]);
            let start = [p[0], p[1], face + 5f64.to_radians() * j(3)];
            (start, densify(&[[p[0], p[1]], at(0.7), at(0.0), inside], 0.1), false)
        }
        Scene::Exit | Scene::ExitWithPerson => {
            let start = [inside[0] + 0.05 * j(1), inside[1] + 0.05 * j(2), into + 3f64.to_radians() * j(3)];
            (start, densify(&[[start[0], start[1]], at(0.0), at(1.4)], 0.1), true)
        }
        Scene::Corridor => unreachable!("handled above"),
    };
    // The car stands at the first floor with its doors held open (before anyone moves).
    sim.elevators.car_call(car, 0);
    sim.elevators.cars[car].hold = true;
    for _ in 0..60 {
        sim.step(0.1);
    }
    if sim.elevators.door_on(car, 0) < 0.99 {
        bail!("the car's doors did not open");
    }
    if s.person_inside || scene == Scene::ExitWithPerson {
        let p = sim.add_person(0, corner);
        if scene == Scene::ExitWithPerson {
            // They leave for the node nearest the door that is not where the robot goes
            // (at least 2.5 m from its goal), so that both have somewhere to be.
            let g = &sim.graph;
            let (target, goal) = (at(0.0), at(1.4));
            let d = |n: &storey_map::Node, q: [f64; 2]| (n.position[0] - q[0]).hypot(n.position[1] - q[1]);
            let node = g
                .nodes
                .iter()
                .filter(|n| n.floor.0 == 0 && d(n, goal) >= 2.5)
                .min_by(|a, b| d(a, target).total_cmp(&d(b, target)))
                .context("no node on the first floor")?;
            let name = format!("{}:{}", g.floors[node.floor.0 as usize].name, node.id);
            sim.send_person(p, &name)?;
        }
    }
    sim.place_robot(&floor_name, start)?;
    Ok(Staged { sim, path, reverse })
}

/// Runs one scene with the setup's controller.
pub fn run(spec: &BuildingSpec, scene: Scene, s: &SceneSetup) -> Result<Outcome> {
    let Staged { mut sim, path, reverse } = setup(spec, scene, s)?;
    let goal = *path.last().context("an empty route")?;
    let cfg = &s.robot;
    let mut teb = None;
    let mut pursuit = None;
    match cfg.controller {
        ControllerKind::Teb => {
            let mut c = TebController::new(cfg.teb.clone(), cfg.tracker.clone(), &cfg.base)?;
            c.set_reverse(reverse);
            c.set_path(&path);
            teb = Some(c);
        }
        ControllerKind::PurePursuit => {
            let mut c = PurePursuit::new(cfg.follower.clone(), cfg.base.clone());
            c.set_path(&path);
            pursuit = Some(c);
        }
    }
    let (front, rear) = (LaserModel::front(), LaserModel::rear());
    let dt = 0.1;
    let mut o = Outcome {
        success: false,
        collisions: 0,
        contacts: Vec::new(),
        min_clearance_m: f64::INFINITY,
        time_s: 0.0,
        goal_err_m: f64::INFINITY,
        cycle_ms: Vec::new(),
        commands: Vec::new(),
        trajectory: Vec::new(),
        goal,
        floor: sim.robot.as_ref().map_or(0, |r| r.floor),
        snapshots: Vec::new(),
    };
    let mut reached = false;
    let mut step = 0usize;
    while sim.time < s.limit_s {
        let r = sim.robot.as_ref().context("no robot")?;
        let pose = r.pose;
        let f = front.to_base(&sim.laser_scan(&front)?);
        let b = rear.to_base(&sim.laser_scan(&rear)?);
        let ctx = LocalContext { pose, front: &f, rear: &b, dt, goal_tolerance_m: 0.1 };
        let t0 = Instant::now();
        let out = match (&mut teb, &mut pursuit) {
            (Some(c), _) => c.compute(&ctx),
            (_, Some(c)) => c.compute(&ctx),
            _ => unreachable!("one controller is set"),
        };
        o.cycle_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        let v = match out {
            Ok(v) => v,
            Err(Stop::GoalReached) => {
                reached = true;
                break;
            }
            Err(_) => Velocity::default(),
        };
        if let (Some(c), true) = (&teb, step.is_multiple_of(10)) {
            let (sn, cs) = pose[2].sin_cos();
            let world = |p: &[f64; 2]| [pose[0] + cs * p[0] - sn * p[1], pose[1] + sn * p[0] + cs * p[1]];
            o.snapshots.push(Snapshot {
                t_s: sim.time,
                pose,
                bands: c.bands().cloned().collect(),
                returns: f.iter().chain(&b).map(world).collect(),
            });
        }
        sim.command(v.v_mps, v.w_rps);
        o.commands.push([v.v_mps, v.w_rps]);
        sim.step(dt);
        step += 1;
        let r = sim.robot.as_ref().context("no robot")?;
        o.trajectory.push(r.pose);
        let p = [r.pose[0], r.pose[1]];
        let radius = r.limits.radius;
        if let Some((d, _)) = sim.nearest_obstacle(r.floor, p, 3.0) {
            o.min_clearance_m = o.min_clearance_m.min(d - radius);
        }
        let pr = sim.world.spec.people.radius_m;
        for q in sim.people.iter().filter(|q| q.floor == r.floor) {
            let d = (q.position[0] - p[0]).hypot(q.position[1] - p[1]) - radius - pr;
            o.min_clearance_m = o.min_clearance_m.min(d);
        }
    }
    let r = sim.robot.as_ref().context("no robot")?;
    o.collisions = r.contacts.len();
    o.contacts = r.contacts.clone();
    o.time_s = sim.time;
    o.goal_err_m = (r.pose[0] - goal[0]).hypot(r.pose[1] - goal[1]);
    o.success = reached && o.goal_err_m <= 0.2 && o.collisions == 0;
    Ok(o)
}
