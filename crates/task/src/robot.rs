//! The robot as a value (DESIGN.md): [`Robot::step`] takes what arrived since the last
//! step and returns a command; it never blocks, sleeps or reads a clock, so the same
//! frames give the same outputs to the bit, behind a simulator or a real driver.

use crate::config::ControllerKind;
use crate::config::RobotConfig;
use crate::controller::{Controller, LocalContext, PurePursuit, Stop};
use crate::error::{Error, Result};
use crate::frame::CameraId;
use crate::frame::{InEvent, LidarSweep, SensorFrame};
use crate::output::{
    Diagnostics, ElevatorRequest, FloorPose, Localization, MarkerSighting, Output, Request, RobotEvent, Velocity,
};

mod deliver;
mod dock;
mod motion;
pub use deliver::{Deliveries, HEARTBEAT_S, Tour};
mod ride;
use crate::pose::{MotionTrack, Pose2, arc, between, compose, flatten, planar};
use crate::state::{BlockReason, Reason, RidePhase, TaskState};
use crate::teb_controller::TebController;
use nalgebra::Isometry3;
use storey_localize::{Confidence, Estimate, Event, FloorMap, Localizer, ScanInput, Twist};
use storey_map::{Bundle, FloorId, Graph};
use storey_plan::{Leg, Planner};

/// Where the robot believes it is: the base's pose at a sweep's start.
#[derive(Clone, Copy, Debug)]
struct Anchor {
    floor: FloorId,
    stamp: f64,
    base: Pose2,
    /// The base's velocity `(v, w)` from the previous anchor (for propagation without
    /// wheel odometry).
    velocity: (f64, f64),
}

/// A pending initialisation.
#[derive(Clone, Copy, Debug)]
struct Guess {
    floor: FloorId,
    xy: [f64; 2],
    yaw: Option<f64>,
}

/// The route being driven.
#[derive(Clone, Debug)]
struct Active {
    goal: String,
    goal_node: usize,
    legs: Vec<Leg>,
    leg: usize,
    /// When the current floor leg started (s) and its length (m).
    leg_start: Option<f64>,
    leg_length_m: f64,
    /// The legs were cleared by a ride: the next plan continues the same drive.
    after_ride: bool,
}

/// The delivery robot's mind (seed paper Fig. 2): localization on the current floor,
/// routes across floors, a local controller, and the task state.
pub struct Robot {
    config: RobotConfig,
    graph: Graph,
    planner: Planner,
    localizer: Localizer,
    /// Localizer floor index of each graph floor (`None`: the floor has no cloud).
    loc_index: Vec<Option<usize>>,
    /// Graph floor of each localizer floor.
    loc_floor: Vec<FloorId>,
    controller: Box<dyn Controller + Send>,
    /// `T_B←S`: the LiDAR on the base.
    t_base_lidar: Isometry3<f64>,
    motion: MotionTrack,
    state: TaskState,
    /// The state to go back to when the localizer recovers.
    before_lost: Option<TaskState>,
    guess: Option<Guess>,
    anchor: Option<Anchor>,
    active: Option<Active>,
    last_step: Option<f64>,
    next_request: u64,
    /// The next elevator API request id.
    next_api: u64,
    /// The elevator ride in progress.
    ride: Option<ride::Ride>,
    /// What the robot knows of the elevator bank.
    book: ride::Book,
    /// Banks closed to the planner because all their cars were out of service; open
    /// again at the next goal.
    closed_banks: Vec<String>,
    /// The segmentation network the elevator detection reads the front camera with.
    segmenter: Option<Box<dyn storey_perceive::Segmenter + Send>>,
    /// Events for the next output.
    events: Vec<RobotEvent>,
    /// The docking in progress.
    docking: Option<dock::Docking>,
    /// The station's markers are found with them.
    eyes: dock::MarkerEyes,
    /// Markers seen in this step's images.
    markers: Vec<MarkerSighting>,
    /// The cameras the next frame should bring.
    cameras_wanted: Vec<CameraId>,
    /// The control center's link, once connected.
    center: Option<deliver::CenterLink>,
    /// The last registered sweep: its stamp and whether it was accepted.
    registered: Option<(f64, bool)>,
    /// The time the localizer's pose is for (its last scan, or a pose put there): the
    /// start of the wheel odometry its next scan is given.
    loc_stamp: Option<f64>,
    /// Whether this step's frame was to bring a LiDAR sweep (the last output's `lidar`).
    sweep_wanted: bool,
    /// The front and rear laser ranges at the last registered sweep ...
    lasers_registered: [Option<Vec<f32>>; 2],
    /// ... and whether this step's differ from them (the scene moved: no standing by).
    scene_moved: bool,
    /// The tour being delivered.
    tour: Option<Tour>,
    /// What the tours came to.
    deliveries: Deliveries,
}

impl Robot {
    /// A robot on `bundle` (its stacked floors and graph) with `config` (validated here).
    /// Every floor's map is prepared for registration now, as a robot loads its map at
    /// start-up; the window of the floor a ride goes to is built while the robot waits at
    /// the hall, so the first sweep there does not wait for it.
    pub fn new(bundle: &Bundle, config: RobotConfig) -> Result<Robot> {
        config.validate()?;
        let localizer = Localizer::from_bundle(bundle, config.localizer.clone())?;
        Robot::with_localizer(bundle.graph.clone(), localizer, config)
    }

    /// A robot on maps held in memory: the graph and the floors' clouds (each named as a
    /// floor of the graph), as an integration that builds its map itself gives them.
    pub fn from_maps(graph: Graph, floors: Vec<FloorMap>, config: RobotConfig) -> Result<Robot> {
        config.validate()?;
        let localizer = Localizer::new(floors, config.localizer.clone())?;
        Robot::with_localizer(graph, localizer, config)
    }

    fn with_localizer(graph: Graph, mut localizer: Localizer, config: RobotConfig) -> Result<Robot> {
        let mut loc_index = vec![None; graph.floors.len()];
        let mut loc_floor = Vec::new();
        for (k, f) in localizer.floors().iter().enumerate() {
            let id = graph.floor(&f.name).ok_or_else(|| {
                Error::Map(format!("floor {} has a cloud but the graph has no floor of that name", f.name))
            })?;
            loc_index[id.0 as usize] = Some(k);
            loc_floor.push(id);
        }
        for k in 0..loc_floor.len() {
            localizer.prepare_floor(k)?;
        }
        let planner = Planner::new(graph.clone(), &config.planner)?;
        let controller: Box<dyn Controller + Send> = match config.controller {
            ControllerKind::Teb => {
                Box::new(TebController::new(config.teb.clone(), config.tracker.clone(), &config.base)?)
            }
            ControllerKind::PurePursuit => Box::new(PurePursuit::new(config.follower.clone(), config.base.clone())),
        };
        let eyes = dock::MarkerEyes::new()?;
        let segmenter: Option<Box<dyn storey_perceive::Segmenter + Send>> =
            match (&config.elevator.aim, &config.elevator.segmenter) {
                (crate::BoardingAim::Map, _) | (_, crate::SegmenterSource::External) => None,
                (_, crate::SegmenterSource::Builtin) => {
                    Some(Box::new(storey_perceive::OnnxSegmenter::builtin().map_err(Error::Segmenter)?))
                }
                (_, crate::SegmenterSource::Model(path)) => {
                    Some(Box::new(storey_perceive::OnnxSegmenter::load(path).map_err(Error::Segmenter)?))
                }
            };
        let l = &config.lidar;
        let t_base_lidar = planar([l.x_m, l.y_m, l.yaw_rad], l.z_m);
        Ok(Robot {
            graph,
            planner,
            localizer,
            loc_index,
            loc_floor,
            controller,
            t_base_lidar,
            motion: MotionTrack::default(),
            state: TaskState::Lost,
            before_lost: None,
            guess: None,
            anchor: None,
            active: None,
            last_step: None,
            next_request: 1,
            next_api: 1,
            ride: None,
            book: ride::Book::default(),
            closed_banks: Vec::new(),
            segmenter,
            events: Vec::new(),
            docking: None,
            eyes,
            markers: Vec::new(),
            cameras_wanted: Vec::new(),
            center: None,
            registered: None,
            loc_stamp: None,
            sweep_wanted: true,
            lasers_registered: [None, None],
            scene_moved: false,
            tour: None,
            deliveries: Deliveries::default(),
            config,
        })
    }

    /// Replaces the local controller (the timed elastic band goes in here).
    pub fn set_controller(&mut self, controller: Box<dyn Controller + Send>) {
        self.controller = controller;
    }

    /// The segmentation network for the front camera (labels `elevator_door`, `robot`),
    /// which `elevator.aim = "camera"` boards by, in place of the one `elevator.segmenter`
    /// gave (`"external"`: none until this is called; without one, that aim boards by the
    /// map).
    pub fn set_segmenter(&mut self, segmenter: Box<dyn storey_perceive::Segmenter + Send>) {
        self.segmenter = Some(segmenter);
    }

    /// The configuration.
    pub fn config(&self) -> &RobotConfig {
        &self.config
    }

    /// The map's graph.
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// The route planner.
    pub fn planner(&self) -> &Planner {
        &self.planner
    }

    /// The localizer (read only: the robot owns its state).
    pub fn localizer(&self) -> &Localizer {
        &self.localizer
    }

    /// The task state.
    pub fn state(&self) -> &TaskState {
        &self.state
    }

    /// The floor the robot is on, once localized.
    pub fn floor(&self) -> Option<FloorId> {
        self.anchor.map(|a| a.floor)
    }

    /// The route being driven (its legs), if any.
    pub fn route(&self) -> Option<&[Leg]> {
        self.active.as_ref().map(|a| a.legs.as_slice())
    }

    fn loc_index(&self, floor: FloorId) -> Result<usize> {
        self.loc_index
            .get(floor.0 as usize)
            .copied()
            .flatten()
            .ok_or_else(|| Error::UnknownFloor(format!("{} (no map cloud for it)", floor.0)))
    }

    /// Initialises from a coarse guess (an operator's click, a known start node): the
    /// next sweep is matched around `xy` on `floor` within `task.init_radius_m`, at
    /// `yaw` or searching every heading. The robot is [`TaskState::Lost`] until it fits.
    pub fn set_initial_guess(&mut self, floor: FloorId, xy: [f64; 2], yaw: Option<f64>) -> Result<()> {
        self.loc_index(floor)?;
        if !(xy[0].is_finite() && xy[1].is_finite() && yaw.is_none_or(f64::is_finite)) {
            return Err(Error::Config {
                field: "initial guess".into(),
                value: format!("{xy:?} {yaw:?}"),
                expected: "finite coordinates",
            });
        }
        self.guess = Some(Guess { floor, xy, yaw });
        Ok(())
    }

    /// Sets the base's pose outright (`[x, y, yaw]` in `floor`'s map frame, at `stamp`):
    /// the next sweeps converge from it.
    pub fn set_pose(&mut self, floor: FloorId, pose: Pose2, stamp: f64) -> Result<()> {
        let k = self.loc_index(floor)?;
        self.put_localizer(k, planar(pose, 0.0) * self.t_base_lidar, stamp)?;
        self.anchor = Some(Anchor { floor, stamp, base: pose, velocity: (0.0, 0.0) });
        self.guess = None;
        self.registered = None;
        if self.state == TaskState::Lost {
            let back = self.before_lost.take().unwrap_or(TaskState::Idle);
            self.transition(back, Reason::Localized);
        }
        Ok(())
    }

    /// Drives to `goal` (a room number, a node name, `dock`, `FLOOR:ID`) on any floor.
    /// An unknown goal is an error and changes nothing; a goal given before the robot is
    /// localized is planned once it is.
    pub fn go_to(&mut self, goal: &str) -> Result<()> {
        let goal_node = self.planner.find(goal)?;
        self.reopen_banks();
        let now = self.last_step.unwrap_or(0.0);
        let was_docking = self.docking.is_some();
        if was_docking && self.docking_goal(goal, goal_node, now) {
            return Ok(());
        }
        // Still docking: leaving the station first (the route is planned once out of it).
        let leaving = self.docking.is_some();
        self.active = Some(Active {
            goal: goal.to_owned(),
            goal_node,
            legs: Vec::new(),
            leg: 0,
            leg_start: None,
            leg_length_m: 0.0,
            after_ride: leaving,
        });
        match self.state.clone() {
            TaskState::Docking { phase, .. } if leaving => {
                self.state = TaskState::Docking { phase, goal: Some(goal.to_owned()) };
            }
            // An approach dropped for another goal: planned from here at the next step.
            _ if was_docking => self.transition(TaskState::Idle, Reason::Cancelled),
            _ => {}
        }
        Ok(())
    }

    /// Drops the goal: the robot stops and is idle.
    pub fn cancel(&mut self) {
        self.reopen_banks();
        self.active = None;
        self.ride = None;
        self.drop_docking(self.last_step.unwrap_or(0.0));
        if !matches!(self.state, TaskState::Lost) {
            self.transition(TaskState::Idle, Reason::Cancelled);
        }
    }

    /// Changes the state; the transition goes into the next output's events (a change made
    /// between steps, by [`Robot::cancel`] or [`Robot::set_pose`], into the next step's).
    fn transition(&mut self, to: TaskState, reason: Reason) {
        let from = self.state.kind();
        let t_s = self.last_step.unwrap_or(0.0);
        tracing::info!(t_s, ?from, to = ?to.kind(), ?reason, "task state");
        self.events.push(RobotEvent::Transition { from, to: to.kind(), reason });
        self.state = to;
    }

    /// One step: reads `frame` (what arrived since the last step), returns the command
    /// until the next. `now` is the time the command is for (s, the sensors' clock).
    pub fn step(&mut self, frame: &SensorFrame, now: f64) -> Output {
        if !now.is_finite() {
            // Nothing can be timed against it: stand, and say why.
            self.events.push(RobotEvent::NonFiniteTime);
            let events = std::mem::take(&mut self.events);
            let diagnostics = Diagnostics { pose: None, localization: None, events, markers: Vec::new() };
            return Output {
                command: Velocity::default(),
                requests: Vec::new(),
                cameras: Vec::new(),
                lidar: true,
                center: self.center_frames(),
                state: self.state.clone(),
                diagnostics,
            };
        }
        let dt = self.last_step.map_or(self.config.lidar.sweep_s(), |t| (now - t).max(0.0));
        self.last_step = Some(now);
        self.motion.push(&frame.odometry, &frame.imu, self.config.task.odometry_history_s);
        let mut requests = Vec::new();
        for e in &frame.events {
            self.on_event(e, now);
        }
        let lasers = [&frame.front_laser, &frame.rear_laser];
        self.scene_moved = lasers.iter().zip(&self.lasers_registered).any(|(now, then)| match (now, then) {
            (Some(now), Some(then)) => ranges_differ(&now.ranges, then),
            _ => false,
        });
        let registered = self.registered;
        let localization = match &frame.lidar {
            Some(s) => self.localize(s),
            // Declined: the pose runs on by odometry to where the sweep would have started.
            None if !self.sweep_wanted => {
                self.anchor.and_then(|a| self.dead_reckon(a, now - self.config.lidar.sweep_s()))
            }
            None => None,
        };
        if self.registered != registered {
            self.lasers_registered = lasers.map(|l| l.as_ref().map(|l| l.ranges.clone()));
        }
        let pose = self.pose_at(now);
        let command = match pose {
            Some(p) => self.drive(p, frame, now, dt, &mut requests),
            None => Velocity::default(),
        };
        self.deliver_step(now, &mut requests);
        let b = &self.config.base;
        let command = Velocity {
            v_mps: command.v_mps.clamp(-b.v_max_mps, b.v_max_mps),
            w_rps: command.w_rps.clamp(-b.w_max_rps, b.w_max_rps),
        };
        self.sweep_wanted = !self.declines_next_sweep(now);
        Output {
            command,
            requests,
            cameras: std::mem::take(&mut self.cameras_wanted),
            lidar: self.sweep_wanted,
            center: self.center_frames(),
            state: self.state.clone(),
            diagnostics: Diagnostics {
                pose,
                localization,
                events: std::mem::take(&mut self.events),
                markers: std::mem::take(&mut self.markers),
            },
        }
    }

    fn on_event(&mut self, e: &InEvent, now: f64) {
        match e {
            InEvent::Elevator(e) => self.on_elevator(e, now),
            InEvent::Station(e) => self.on_station(e, now),
            InEvent::Center(e) => self.on_center(e),
            InEvent::ParcelBox(e) => self.on_box(e),
        }
    }

    /// Starts building floor `to`'s window where the ride will leave the robot, so the
    /// first sweep there does not wait for it.
    fn prefetch_floor(&mut self, from: FloorId, to: FloorId) {
        let (Ok(a), Ok(b)) = (self.loc_index(from), self.loc_index(to)) else { return };
        let carried = self.localizer.carry(a, b, &self.localizer.pose());
        if let Err(err) = carried.and_then(|p| self.localizer.prefetch_window(b, &p)) {
            tracing::warn!(%err, "could not prepare the next floor's window");
        }
    }

    /// Localizes one sweep (or initialises on it); updates the anchor and the Lost state.
    fn localize(&mut self, sweep: &LidarSweep) -> Option<Localization> {
        let sweep_s = self.config.lidar.sweep_s();
        let mount = self.t_base_lidar;
        let in_sensor = |m: Pose2| mount.inverse() * planar(m, 0.0) * mount;
        let previous = self.loc_stamp.or(self.anchor.map(|a| a.stamp));
        let odometry = previous.and_then(|p| self.motion.motion(p, sweep.stamp)).map(in_sensor);
        let twist =
            self.motion.motion(sweep.stamp, sweep.stamp + sweep_s).map(|m| Twist::from_motion(&in_sensor(m), sweep_s));
        let gyro_z = self.motion.gyro(sweep.stamp, sweep.stamp + sweep_s);
        // The gyro measures the base's yaw rate, the sensor's too (the mount is planar).
        let input = ScanInput { stamp: sweep.stamp, points: &sweep.points, t: Some(&sweep.t), odometry, gyro_z, twist };
        if let Some(g) = self.guess {
            return self.initialise(g, &input);
        }
        let anchor = self.anchor?;
        if !self.registering() || !self.sweep_wanted || self.standing_by(sweep.stamp) {
            return self.dead_reckon(anchor, sweep.stamp);
        }
        let est = self.localizer.update(&input);
        self.loc_stamp = Some(sweep.stamp);
        let good = est.accepted && !est.lost;
        self.registered = Some((sweep.stamp, good));
        let floor = self.loc_floor.get(est.floor).copied().unwrap_or(anchor.floor);
        let base = flatten(&(est.pose * mount.inverse()));
        let gap = sweep.stamp - anchor.stamp;
        let velocity = if gap > 1e-6 {
            let d = between(anchor.base, base);
            (d[0] / gap, d[2] / gap)
        } else {
            anchor.velocity
        };
        self.anchor = Some(Anchor { floor, stamp: sweep.stamp, base, velocity });
        if est.events.contains(&Event::Lost) && self.state != TaskState::Lost {
            self.before_lost = Some(self.state.clone());
            self.transition(TaskState::Lost, Reason::LocalizationLost);
        }
        if est.events.contains(&Event::Recovered) && self.state == TaskState::Lost {
            let back = self.before_lost.take().unwrap_or(TaskState::Idle);
            self.transition(back, Reason::Localized);
        }
        self.settle_sweep(est.accepted && !est.lost);
        Some(self.report(&est, floor, base))
    }

    /// Puts the localizer on floor `k` at the sensor pose `pose` of time `stamp` (the
    /// start of the wheel odometry its next scan is given).
    fn put_localizer(&mut self, k: usize, pose: Isometry3<f64>, stamp: f64) -> Result<()> {
        self.loc_stamp = Some(stamp);
        Ok(self.localizer.set_floor(k, pose)?)
    }

    /// Waiting (at a door, idle, at a hall for a car) after an accepted registration less
    /// than `task.update_max_s` ago, with the base, to the sweep's end, within
    /// `update_min_d_m` and `update_min_a_deg` of where it was then (AMCL's update
    /// thresholds), and with the lasers seeing what they saw then: the sweep need not be
    /// registered. Never without wheel odometry (nothing would say it moved), nor when the
    /// scene moved (a car's door opening at the hall: registered sweep by sweep, the
    /// overlap falls gradually; a second later at once, which is how a kidnapping looks).
    fn standing_by(&self, stamp: f64) -> bool {
        let t = &self.config.task;
        let Some((last, true)) = self.registered else { return false };
        // At a hall too, calling and waiting for the car (the walk to the car's hall and
        // the turn to face it move the base, and are registered).
        let waiting = matches!(
            self.state,
            TaskState::Idle
                | TaskState::Arrived { .. }
                | TaskState::Delivering { .. }
                | TaskState::Elevator { phase: RidePhase::Calling | RidePhase::Waiting, .. }
        );
        if !waiting || self.scene_moved || stamp - last >= t.update_max_s {
            return false;
        }
        self.motion
            .motion(last, stamp + self.config.lidar.sweep_s())
            .is_some_and(|m| m[0].hypot(m[1]) < t.update_min_d_m && m[2].abs() < t.update_min_a_deg.to_radians())
    }

    /// Whether the sweep that starts at `next` would not be registered: not registering
    /// now (in a car, docking by the markers), standing by (as far as the newest wheel
    /// velocities say), or driving a floor leg with wheel odometry less than
    /// `task.drive_register_s` after an accepted registration.
    fn declines_next_sweep(&self, next: f64) -> bool {
        if self.anchor.is_none() || self.guess.is_some() || self.looking() {
            return false;
        }
        if !self.registering() || self.standing_by(next) {
            return true;
        }
        let Some((last, true)) = self.registered else { return false };
        let half = 0.5 * self.config.lidar.sweep_s();
        matches!(self.state, TaskState::Driving { .. })
            && next - last < self.config.task.drive_register_s - half
            && self.motion.motion(last, next).is_some()
    }

    /// A sweep not registered (in an elevator car, standing by, declined): the anchor
    /// moves on by odometry and the report says so (not accepted, low confidence).
    fn dead_reckon(&mut self, anchor: Anchor, stamp: f64) -> Option<Localization> {
        let at = self.pose_at(stamp)?;
        self.anchor = Some(Anchor { stamp, base: at.pose, ..anchor });
        Some(Localization {
            at_sweep: at,
            accepted: false,
            confidence: Confidence::Low,
            lost: false,
            overlap: 0.0,
            events: Vec::new(),
            times: Default::default(),
        })
    }

    fn initialise(&mut self, g: Guess, input: &ScanInput) -> Option<Localization> {
        let k = self.loc_index(g.floor).ok()?;
        let z = self.config.lidar.z_m;
        // The guess is the base's; the search's position grid covers the sensor's offset.
        let xy = match g.yaw {
            Some(y) => {
                let s = compose([g.xy[0], g.xy[1], y], [self.config.lidar.x_m, self.config.lidar.y_m, 0.0]);
                [s[0], s[1]]
            }
            None => g.xy,
        };
        let yaw = g.yaw.map(|y| y + self.config.lidar.yaw_rad);
        match self.localizer.initialize(k, input, xy, z, yaw, self.config.task.init_radius_m) {
            Ok(true) => {
                let pose = self.localizer.pose();
                let base = flatten(&(pose * self.t_base_lidar.inverse()));
                self.anchor = Some(Anchor { floor: g.floor, stamp: input.stamp, base, velocity: (0.0, 0.0) });
                self.loc_stamp = Some(input.stamp);
                self.guess = None;
                let back = self.before_lost.take().unwrap_or(TaskState::Idle);
                self.transition(back, Reason::Localized);
                Some(Localization {
                    at_sweep: FloorPose { floor: g.floor, pose: base, stamp: input.stamp },
                    accepted: true,
                    confidence: Confidence::High,
                    lost: false,
                    overlap: 1.0,
                    events: Vec::new(),
                    times: Default::default(),
                })
            }
            Ok(false) | Err(_) => {
                self.events.push(RobotEvent::InitialisationFailed);
                None
            }
        }
    }

    fn report(&self, est: &Estimate, floor: FloorId, base: Pose2) -> Localization {
        Localization {
            at_sweep: FloorPose { floor, pose: base, stamp: est.stamp },
            accepted: est.accepted,
            confidence: est.confidence,
            lost: est.lost,
            overlap: est.overlap,
            events: est.events.clone(),
            times: est.times,
        }
    }

    /// The base's pose at `t`: the last sweep's estimate moved on by wheel odometry (or,
    /// without it, at the velocity between the last two estimates).
    fn pose_at(&self, t: f64) -> Option<FloorPose> {
        let a = self.anchor?;
        let moved = match self.motion.motion(a.stamp, t) {
            Some(m) => m,
            None => arc(a.velocity.0, a.velocity.1, (t - a.stamp).clamp(0.0, 0.5)),
        };
        Some(FloorPose { floor: a.floor, pose: compose(a.base, moved), stamp: t })
    }

    /// The task level: the command for this step in the current state.
    fn drive(
        &mut self,
        pose: FloorPose,
        frame: &SensorFrame,
        now: f64,
        dt: f64,
        requests: &mut Vec<Request>,
    ) -> Velocity {
        if matches!(self.state, TaskState::Lost) {
            return Velocity::default();
        }
        let front = frame.front_laser.as_ref().map(|s| s.points_in_base(&self.config.front_laser)).unwrap_or_default();
        let rear = frame.rear_laser.as_ref().map(|s| s.points_in_base(&self.config.rear_laser)).unwrap_or_default();
        if matches!(self.state, TaskState::Elevator { .. }) {
            self.look(frame, pose.pose);
            return self.ride_step(pose.pose, (&front, &rear), now, dt, requests);
        }
        if matches!(self.state, TaskState::Docking { .. }) {
            return self.dock_step(pose.pose, frame, (&front, &rear), now, requests);
        }
        let Some(mut a) = self.active.take() else { return Velocity::default() };
        if a.legs.is_empty() {
            // A new goal, or the rest of the route after a ride.
            match self.planner.route_from_pose(
                pose.floor,
                [pose.pose[0], pose.pose[1]],
                self.config.task.max_snap_m,
                a.goal_node,
            ) {
                Ok(route) => {
                    a.legs = route.legs;
                    a.leg = 0;
                    a.leg_start = None;
                    let state = TaskState::Driving { goal: a.goal.clone(), leg: 0, legs: a.legs.len() };
                    if std::mem::take(&mut a.after_ride) {
                        // The rest of a route after a ride: the same state, a new plan.
                        self.state = state;
                    } else {
                        self.transition(state, Reason::GoalSet);
                    }
                }
                Err(e) => {
                    let goal = a.goal.clone();
                    self.transition(TaskState::Blocked { goal, reason: BlockReason::NoRoute(e) }, Reason::NoRoute);
                    return Velocity::default();
                }
            }
        }
        let path = match a.legs.get(a.leg) {
            Some(Leg::Floor { path, base_nodes, .. }) => {
                let hall = match a.legs.get(a.leg + 1) {
                    Some(Leg::Elevator { .. }) => {
                        base_nodes.len().checked_sub(2).map(|i| self.graph.nodes[base_nodes[i]].position)
                    }
                    // A route to the station ends in front of it: docking is by markers.
                    None if self.is_dock(a.goal_node) => self.station_front(a.goal_node),
                    _ => None,
                };
                cut_at(path, hall)
            }
            _ => Vec::new(),
        };
        if a.leg_start.is_none() {
            // Forwards again after a move out of a car in reverse that ended early.
            self.controller.set_reverse(false);
            self.controller.set_path(&path);
            a.leg_start = Some(now);
            a.leg_length_m = path.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
        }
        let ctx = LocalContext {
            pose: pose.pose,
            front: &front,
            rear: &rear,
            dt,
            goal_tolerance_m: self.config.task.goal_tolerance_m,
        };
        let result = self.controller.compute(&ctx);
        let command = match result {
            Ok(v) => v,
            Err(Stop::Obstacle) => {
                self.events.push(RobotEvent::ObstacleAhead);
                Velocity::default()
            }
            Err(Stop::GoalReached | Stop::NoPath) => {
                match a.legs.get(a.leg + 1) {
                    Some(Leg::Elevator { bank, from, to, entry, exit, .. }) => {
                        let request = ElevatorRequest {
                            id: self.next_request,
                            bank: bank.clone(),
                            from: *from,
                            to: *to,
                            entry: *entry,
                            exit: *exit,
                        };
                        self.next_request += 1;
                        let goal = a.goal.clone();
                        a.leg += 1;
                        self.active = Some(a);
                        self.begin_ride(request, goal, now);
                    }
                    Some(Leg::Floor { .. }) => {
                        a.leg += 1;
                        a.leg_start = None;
                        self.active = Some(a);
                    }
                    None if self.is_dock(a.goal_node) => self.station_reached(a.goal_node, now),
                    None => {
                        let goal = a.goal.clone();
                        self.transition(TaskState::Arrived { goal }, Reason::GoalReached);
                    }
                }
                return Velocity::default();
            }
        };
        let patience = a.leg_length_m * self.config.task.patience_s_per_m + self.config.task.patience_extra_s;
        if a.leg_start.is_some_and(|t| now - t > patience) {
            let end = path.last().copied().unwrap_or([pose.pose[0], pose.pose[1]]);
            let left_m = (end[0] - pose.pose[0]).hypot(end[1] - pose.pose[1]);
            let reason = BlockReason::Stuck { left_m, path_m: a.leg_length_m };
            let goal = a.goal.clone();
            self.transition(TaskState::Blocked { goal, reason }, Reason::Stuck);
            return Velocity::default();
        }
        self.active = Some(a);
        command
    }
}

impl Robot {
    /// Opens the banks a ride closed (a new goal tries every bank again).
    fn reopen_banks(&mut self) {
        for bank in std::mem::take(&mut self.closed_banks) {
            if let Err(e) = self.planner.set_bank_closed(&bank, false) {
                tracing::warn!(%bank, %e, "reopening a bank");
            }
        }
    }

    /// Drives on to `goal` after a blind stretch (a ride, the station): the rest of the
    /// route is planned from where the robot stands, in the same drive.
    fn resume_route(&mut self, goal: String, reason: Reason) {
        if let Some(a) = &mut self.active {
            a.legs.clear();
            a.after_ride = true;
        }
        self.transition(TaskState::Driving { goal, leg: 0, legs: 0 }, reason);
    }
}

/// `path` up to its point nearest `at` (the whole path without `at`).
fn cut_at(path: &[[f64; 2]], at: Option<[f64; 2]>) -> Vec<[f64; 2]> {
    let Some(h) = at.filter(|_| !path.is_empty()) else { return path.to_vec() };
    let d = |p: &[f64; 2]| (p[0] - h[0]).powi(2) + (p[1] - h[1]).powi(2);
    let cut = (0..path.len()).min_by(|&a, &b| d(&path[a]).total_cmp(&d(&path[b]))).unwrap_or(0);
    path[..=cut].to_vec()
}

/// A laser's beams moved by more than this (m) ...
const MOVED_BEAM_M: f32 = 0.1;
/// ... in more than this share of its beams (and at least three): the scene moved.
const MOVED_SHARE: f64 = 0.01;

/// Whether two scans of one laser see different scenes (a beam moved, appeared or went).
fn ranges_differ(now: &[f32], then: &[f32]) -> bool {
    if now.len() != then.len() {
        return true;
    }
    let moved = now
        .iter()
        .zip(then)
        .filter(|(a, b)| match (a.is_finite(), b.is_finite()) {
            (true, true) => (**a - **b).abs() > MOVED_BEAM_M,
            (x, y) => x != y,
        })
        .count();
    moved > 3.max((MOVED_SHARE * now.len() as f64) as usize)
}

#[cfg(test)]
mod tests {
    use super::ranges_differ;

    #[test]
    fn a_scene_moves_when_a_door_opens_not_with_range_noise() {
        let then: Vec<f32> = (0..720).map(|i| 2.0 + (i % 7) as f32 * 0.1).collect();
        // Range noise of a few centimetres on every beam: the same scene.
        let noisy: Vec<f32> = then.iter().enumerate().map(|(i, r)| r + 0.03 * ((i % 5) as f32 - 2.0) / 2.0).collect();
        assert!(!ranges_differ(&noisy, &then));
        // A door 1 m wide at 2 m opens: ~30 beams now reach 2 m further into the car.
        let mut open = then.clone();
        open[340..370].iter_mut().for_each(|r| *r += 2.0);
        assert!(ranges_differ(&open, &then));
        // Three beams (a passing hand) are not enough; beams that vanish count.
        let mut few = then.clone();
        few[10..13].iter_mut().for_each(|r| *r = f32::INFINITY);
        assert!(!ranges_differ(&few, &then));
        few[13..20].iter_mut().for_each(|r| *r = f32::NAN);
        assert!(ranges_differ(&few, &then));
        assert!(ranges_differ(&then[1..], &then), "another scanner's scan");
    }
}
