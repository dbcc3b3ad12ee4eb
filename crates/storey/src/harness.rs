//! The simulator harness: couples a [`Robot`] (storey-task, which never sees the
//! simulator) to a [`Sim`] from outside, as a real robot is coupled to its drivers. The
//! harness owns the simulated clock; each cycle it applies the robot's last command to the
//! simulated base for one LiDAR sweep, turns the simulator's sensor output into a
//! [`SensorFrame`], steps the robot, carries its elevator API messages to the simulated
//! bank (a [`Service`] over the simulator's cars, the same one `storey elevator serve`
//! puts behind a socket) and the bank's frames back (delivered at the next step, in the
//! order made: a day stays deterministic), and measures every estimate against the
//! simulator's truth. The car the robot drives into carries it; nothing is teleported.

use anyhow::{Context, Result, anyhow, bail};
use nalgebra::Isometry3;
use std::collections::VecDeque;
use std::path::Path;
use std::time::Instant;
use storey_elevator::bridge::{BankLink, Command, apply, state_of};
use storey_elevator::client::{ClientOptions, Link};
use storey_elevator::server::{Server, ServerOptions};
use storey_elevator::{Bank, Layout, Out, Service, Site, SiteOptions, message};
use storey_localize::{Confidence, Event, StageTimes};
use storey_map::{Bundle, FloorId};
use storey_sim::{CameraModel, LaserModel, LidarModel, MaskErrors, SharedSim, Sim, SimSegmenter};
use storey_task::pose::{Pose2, flatten, planar, wrap};
use storey_task::{
    BoxRequest, CameraId, CameraImage, CameraMount, DockPhase, ImuSample, InEvent, LaserMount, LaserScan, LidarSweep,
    Output, Request, Robot, RobotConfig, RobotEvent, SensorFrame, StationEvent, StationRequest, TaskState, Velocity,
    WheelOdometry,
};

/// Bank time 0 as Unix seconds in the elevator API's time stamps (2026-01-05 08:00 UTC,
/// a Monday morning: fixed, so a day's frames are the same every run).
pub const EPOCH_UNIX_S: f64 = 1_767_600_000.0;

/// Harness settings: the simulated sensors and what the robot gets of them.
#[derive(Clone, Debug)]
pub struct HarnessOptions {
    /// The 3D LiDAR (its mount goes into the robot's config).
    pub lidar: LidarModel,
    /// The robot's configuration; the harness sets its sensor mounts from the simulated
    /// sensors, as a calibration would.
    pub robot: RobotConfig,
    /// Give the robot wheel odometry.
    pub wheel_odometry: bool,
    /// Give the robot the gyro.
    pub use_imu: bool,
    /// The simulated bank's ids and limits.
    pub site: SiteOptions,
    /// The docking station's manipulator: seconds from the robot's load request to the
    /// parcels in its box.
    pub loading_s: f64,
}

/// The simulated docking station: parcels waiting to be loaded, trip by trip, and what
/// it has loaded.
#[derive(Clone, Debug, Default)]
pub struct Station {
    /// Parcels per load, in order: the manipulator loads the first when the robot asks.
    pub waiting: VecDeque<usize>,
    /// Every load: the simulation time the parcels were in the box, and how many.
    pub loads: Vec<(f64, usize)>,
    /// The load in progress: done at, parcels.
    pending: Option<(f64, usize)>,
    /// The robot has asked to be loaded and has not been yet (it waits docked until
    /// parcels arrive).
    pub asked: bool,
}

impl Default for HarnessOptions {
    fn default() -> Self {
        HarnessOptions {
            lidar: LidarModel::os1_64(1024),
            robot: RobotConfig::default(),
            wheel_odometry: true,
            use_imu: true,
            site: SiteOptions::default(),
            loading_s: 20.0,
        }
    }
}

/// One localized sweep, measured against the truth.
#[derive(Clone, Debug)]
pub struct Sample {
    /// Simulation time of the sweep's start (s).
    pub time: f64,
    /// Floor index.
    pub floor: usize,
    /// True base pose `[x, y, yaw]` at the sweep's start in the floor's map frame.
    pub truth: [f64; 3],
    /// The robot's estimate of it.
    pub estimate: [f64; 3],
    /// Position error (m).
    pub err_m: f64,
    /// Yaw error (degrees, absolute).
    pub yaw_err_deg: f64,
    /// The estimate propagated to the step's time against the truth then (m): what the
    /// robot steered by.
    pub now_err_m: f64,
    /// Registration accepted.
    pub accepted: bool,
    /// High confidence.
    pub high_confidence: bool,
    /// Lost at this sweep.
    pub lost: bool,
    /// The localizer's events.
    pub events: Vec<Event>,
    /// Its stage times (ms).
    pub times: StageTimes,
    /// Wall time of the whole `Robot::step` (ms).
    pub step_ms: f64,
    /// Sensor cast time (ms; the simulator's cost, not the robot's).
    pub sim_ms: f64,
}

/// How the robot's elevator API messages reach the simulated bank.
enum Bus {
    /// A [`Service`] in process: the robot's frames are handled at step boundaries, the
    /// bank's frames delivered at the next step, in the order made (deterministic).
    Local { service: Box<Service<SharedSim>>, conn: u64 },
    /// The elevator server on a loopback socket (its clock the harness's) and the robot's
    /// socket client ([`Link`]) on the other end: real sockets, real time between them.
    /// The runtime is held for the server's tasks.
    Socket { server: Server<SharedSim>, link: Link, _runtime: tokio::runtime::Runtime },
    /// The elevator server in another process (`storey elevator serve --remote-cars`): the
    /// robot's socket client talks to it, and this simulator's cars are its bank over the
    /// bridge: their state after each step, the server's commands carried out before the
    /// next.
    Remote { bank: Box<BankLink>, layout: Layout, commands: Vec<Command>, link: Link },
}

/// The robot's socket client for the bank at `url`: one token for every group (bank) of
/// the building, each request naming its own.
fn robot_client(url: &str, id: &str, secret: &str, building: &str, groups: usize) -> ClientOptions {
    let mut client = ClientOptions::new(url, id, secret);
    client.scopes = (0..groups).map(|g| Site::call_scope(building, &Site::group_id(g))).collect();
    client
}

/// A robot driven in a simulated building.
pub struct Harness {
    /// The simulator (truth), shared with the elevator service that serves its cars.
    sim: SharedSim,
    /// How the robot's elevator messages reach that service.
    bus: Bus,
    /// The robot.
    pub robot: Robot,
    /// Settings.
    pub options: HarnessOptions,
    /// Every localized sweep.
    pub samples: Vec<Sample>,
    /// True distance driven per floor (m).
    pub distance_m: Vec<f64>,
    /// Elevator rides so far: the base drove into a car and out of it on another floor.
    pub rides: usize,
    /// The floor the base drove into a car at, while it is inside one.
    boarded_at: Option<usize>,
    /// Every elevator API event delivered to the robot, with its simulation time.
    pub elevator_log: Vec<(f64, storey_elevator::Event)>,
    /// Wall time of every `Robot::step` (ms).
    pub step_ms: Vec<f64>,
    /// Every task-state transition with its simulation time.
    pub transitions: Vec<(f64, RobotEvent)>,
    /// Print every sweep on stderr (`STOREY_TRACE` set).
    pub trace: bool,
    /// The docking station's manipulator.
    pub station: Station,
    /// Camera images rendered for the robot (count).
    pub images: usize,
    /// LiDAR sweeps cast (the robot declines those it would not register).
    pub sweeps: usize,
    /// Wall time spent rendering them (s).
    pub camera_s: f64,
    /// Wall time spent casting the LiDAR and the lasers (s).
    pub cast_s: f64,
    /// The control center and the recipients, once attached ([`Harness::attach_desk`]).
    pub desk: Option<crate::desk::Desk>,
    front_camera: CameraModel,
    rear_camera: CameraModel,
    truth_t_b_m: Vec<Isometry3<f64>>,
    front: LaserModel,
    rear: LaserModel,
    command: Velocity,
    events: Vec<InEvent>,
    last: Option<Output>,
    recorder: Option<crate::record::RunRecorder>,
    /// The segmentation the robot reads its front camera with (`elevator.aim = "camera"`):
    /// the simulator's labels of each front image, with a network's errors.
    segmenter: Option<std::sync::Arc<std::sync::Mutex<SimSegmenter>>>,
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
            Ok((name.to_owned(), storey_cloud::pose::from_rows(&m)))
        })
        .collect()
}

/// The simulator's segmentation, shared: the harness shows it each front image it renders,
/// the robot asks it for that image's labels.
struct SharedSegmenter(std::sync::Arc<std::sync::Mutex<SimSegmenter>>);

impl storey_perceive::Segmenter for SharedSegmenter {
    fn segment(&mut self, image: &storey_perceive::apriltag::GrayImage) -> storey_perceive::Result<Vec<u8>> {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).segment(image)
    }
}

fn laser_mount(m: &LaserModel) -> LaserMount {
    LaserMount { x_m: m.mount[0], y_m: m.mount[1], yaw_rad: m.mount[3] }
}

fn camera_mount(m: &CameraModel) -> CameraMount {
    let [x_m, y_m, z_m, yaw_rad] = m.mount;
    CameraMount { x_m, y_m, z_m, yaw_rad, fx: m.fx, fy: m.fy, cx: m.cx, cy: m.cy }
}

fn laser(stamp: f64, s: storey_sim::LaserScan) -> LaserScan {
    LaserScan { stamp, angle_min: s.angle_min, angle_increment: s.angle_increment, ranges: s.ranges }
}

impl Harness {
    /// A robot in `sim` on the surveyed, stacked bundle `map` (with its `truth.json`).
    pub fn new(sim: Sim, map: &Path, mut options: HarnessOptions) -> Result<Harness> {
        let bundle = Bundle::load(map).with_context(|| format!("loading the map {}", map.display()))?;
        let (front, rear) = (LaserModel::front(), LaserModel::rear());
        let c = &mut options.robot;
        let l = &options.lidar;
        (c.lidar.x_m, c.lidar.y_m, c.lidar.z_m, c.lidar.yaw_rad, c.lidar.rate_hz) =
            (l.mount_x, l.mount_y, l.mount_z, 0.0, l.rate_hz);
        (c.front_laser, c.rear_laser) = (laser_mount(&front), laser_mount(&rear));
        let (front_camera, rear_camera) = (CameraModel::front(), CameraModel::rear());
        (c.front_camera, c.rear_camera) = (camera_mount(&front_camera), camera_mount(&rear_camera));
        let mut robot = Robot::new(&bundle, c.clone())?;
        let simulated = c.elevator.segmenter == storey_task::SegmenterSource::External;
        let segmenter = (c.elevator.aim == storey_task::BoardingAim::Camera && simulated).then(|| {
            let s = std::sync::Arc::new(std::sync::Mutex::new(SimSegmenter::new(
                MaskErrors::default(),
                sim.world.spec.seed,
            )));
            robot.set_segmenter(Box::new(SharedSegmenter(s.clone())));
            s
        });
        let truth = read_truth(map)?;
        let mut truth_t_b_m = Vec::new();
        for (k, f) in sim.world.floors.iter().enumerate() {
            let t = truth
                .iter()
                .find(|(n, _)| n == &f.name)
                .ok_or_else(|| anyhow!("truth.json has no floor {}", f.name))?;
            if bundle.graph.floor(&f.name) != Some(FloorId(k as u16)) {
                bail!("the map's floors do not match the building's (floor {} is not number {k} in both)", f.name);
            }
            truth_t_b_m.push(t.1);
        }
        let n = sim.world.floors.len();
        let sim = SharedSim::new(sim);
        let mut service = Service::new(sim.clone(), options.site.clone(), EPOCH_UNIX_S);
        let b = &options.site.building;
        let conn = service.open(vec![format!("robotcall/{b}"), format!("callgiving/{b}")]);
        Ok(Harness {
            sim,
            bus: Bus::Local { service: Box::new(service), conn },
            robot,
            options,
            samples: Vec::new(),
            distance_m: vec![0.0; n],
            rides: 0,
            boarded_at: None,
            elevator_log: Vec::new(),
            step_ms: Vec::new(),
            transitions: Vec::new(),
            trace: std::env::var_os("STOREY_TRACE").is_some(),
            station: Station::default(),
            images: 0,
            sweeps: 0,
            camera_s: 0.0,
            cast_s: 0.0,
            desk: None,
            front_camera,
            rear_camera,
            truth_t_b_m,
            front,
            rear,
            command: Velocity::default(),
            events: Vec::new(),
            last: None,
            recorder: None,
            segmenter,
        })
    }

    /// [`Harness::new`], with the robot's elevator messages over real sockets: the
    /// elevator server (`storey elevator serve`'s) on an ephemeral loopback port serves this
    /// simulator's cars, its clock advanced by the harness, and the robot's socket client
    /// carries the messages (token, session, resends). Not deterministic: the socket takes
    /// real time.
    pub fn over_socket(sim: Sim, map: &Path, options: HarnessOptions) -> Result<Harness> {
        let mut h = Harness::new(sim, map, options)?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .context("starting the elevator server's runtime")?;
        let site = h.options.site.clone();
        let server_options = ServerOptions { site, manual_clock: true, ..ServerOptions::default() };
        let listen = "127.0.0.1:0".parse().context("loopback address")?;
        let server = runtime.block_on(Server::start(h.sim.clone(), server_options, listen))?;
        // The server's service is the one that serves the cars now: its clock starts at
        // the simulator's.
        // A token for every bank (group) of the building: the robot names each request's.
        let (id, secret) = server.credentials();
        let groups = server.with(|s| s.site().groups.len());
        let link = Link::connect(robot_client(&server.url(), &id, &secret, &h.options.site.building, groups))?;
        h.bus = Bus::Socket { server, link, _runtime: runtime };
        Ok(h)
    }

    /// [`Harness::new`], against an elevator server in another process: `url` is what
    /// `storey elevator serve --remote-cars` prints, `client_id` and `client_secret` its
    /// credentials. This simulator's cars become that server's bank over the bridge
    /// (`storey_elevator::bridge`; the server checks they are its building's), and the
    /// robot's socket client rides them through it. Faults are injected at the server
    /// (`--fault`, `POST /sim/faults`). Not deterministic: the sockets take real time.
    pub fn over_remote(
        sim: Sim,
        map: &Path,
        options: HarnessOptions,
        url: &str,
        client_id: &str,
        client_secret: &str,
    ) -> Result<Harness> {
        let mut h = Harness::new(sim, map, options)?;
        let (layout, state) = {
            let sim = h.sim();
            let layout = Bank::layout(&*sim);
            let state = state_of(&*sim, &layout);
            (layout, state)
        };
        let mut bank = BankLink::connect(url, client_id, client_secret, &layout, std::time::Duration::from_secs(10))
            .with_context(|| format!("driving the cars of the elevator server at {url}"))?;
        // The server sees the cars as they are before the robot's first request.
        let commands = bank.exchange(state).with_context(|| format!("the first state to {url}"))?;
        let link =
            Link::connect(robot_client(url, client_id, client_secret, &h.options.site.building, layout.groups.len()))?;
        h.bus = Bus::Remote { bank: Box::new(bank), layout, commands, link };
        Ok(h)
    }

    /// The simulator, locked: read it, or change it (a test placing a person). The lock is
    /// not reentrant: keep the guard within one statement (`h.sim().time`), or bind what
    /// you need and drop it before the next `sim()`, `cycle()` or `go_to()`.
    pub fn sim(&self) -> std::sync::MutexGuard<'_, Sim> {
        self.sim.lock()
    }

    /// [`Harness::sim`] (the same lock; the name says the caller changes it).
    pub fn sim_mut(&mut self) -> std::sync::MutexGuard<'_, Sim> {
        self.sim.lock()
    }

    /// Runs `f` on the elevator service that serves the simulator's cars (a test
    /// injecting a fault, reading its ids, acting as another client); an error when that
    /// service runs in another process ([`Harness::over_remote`]).
    pub fn with_service<R>(&mut self, f: impl FnOnce(&mut Service<SharedSim>) -> R) -> Result<R> {
        match &mut self.bus {
            Bus::Local { service, .. } => Ok(f(service)),
            Bus::Socket { server, .. } => Ok(server.with(f)),
            Bus::Remote { .. } => {
                bail!("the elevator service runs in another process: inject faults there (--fault, POST /sim/faults)")
            }
        }
    }

    /// The robot's position in the estimate's floor frame, truth: where floor `k`'s map
    /// puts the simulated base now.
    fn truth_on(&self, k: usize) -> Result<Pose2> {
        let sim = self.sim();
        let r = sim.robot.as_ref().ok_or_else(|| anyhow!("no robot placed"))?;
        let t = self.truth_t_b_m.get(k).ok_or_else(|| anyhow!("no floor {k}"))?;
        let z = sim.world.floors[k].z0;
        Ok(flatten(&(t.inverse() * planar(r.pose, z))))
    }

    /// The robot's pose and the people within `reach` of it (for traces).
    fn people_near(&self, reach: f64) -> String {
        let r = self.sim().robot.as_ref().map(|r| (r.floor, r.pose));
        let near: Vec<_> = self
            .sim()
            .people
            .iter()
            .filter(|p| {
                r.is_some_and(|r| p.floor == r.0 && (p.position[0] - r.1[0]).hypot(p.position[1] - r.1[1]) < reach)
            })
            .map(|p| (p.position, p.activity.clone()))
            .collect();
        format!("robot {r:?}; people within {reach} m {near:?}")
    }

    /// The bank's messages for the robot since the last call, as events for its next step.
    fn collect_bank_frames(&mut self) {
        let events: Vec<storey_elevator::Event> = match &mut self.bus {
            Bus::Local { service, conn } => service
                .take()
                .into_iter()
                .filter_map(|out| match out {
                    Out::Frame { conn: c, text } if c == *conn => message::decode(&text),
                    _ => None,
                })
                .collect(),
            Bus::Socket { link, .. } | Bus::Remote { link, .. } => link.poll(),
        };
        let t = self.sim().time;
        for e in events {
            self.elevator_log.push((t, e.clone()));
            self.events.push(InEvent::Elevator(e));
        }
    }

    /// Advances the bank (and with it the simulator) by `dt`.
    fn advance(&mut self, dt: f64) -> Result<()> {
        match &mut self.bus {
            Bus::Local { service, .. } => service.advance(dt),
            Bus::Socket { server, .. } => server.with(|s| s.advance(dt)),
            Bus::Remote { bank, layout, commands, .. } => {
                let state = {
                    let mut sim = self.sim.lock();
                    for c in commands.drain(..) {
                        apply(&mut *sim, layout, &c).map_err(|e| anyhow!("the elevator server's {e}"))?;
                    }
                    Bank::advance(&mut *sim, dt);
                    state_of(&*sim, layout)
                };
                *commands = bank.exchange(state).context("the elevator server's bridge")?;
            }
        }
        Ok(())
    }

    /// Sends one of the robot's elevator requests.
    fn send(&mut self, id: u64, group: &str, request: &storey_elevator::Request) {
        let unix_s = EPOCH_UNIX_S + self.sim().time;
        let building = format!("building:{}", self.options.site.building);
        match &mut self.bus {
            Bus::Local { service, conn } => {
                service.handle(*conn, &message::encode(id, request, &building, group, unix_s))
            }
            Bus::Socket { link, .. } | Bus::Remote { link, .. } => {
                if let Err(e) = link.send_in(id, Some(group), request.clone()) {
                    tracing::warn!(%e, "the elevator link is closed");
                }
            }
        }
    }

    /// The robot's true base pose in its floor's map frame (floor index, `[x, y, yaw]`).
    pub fn truth_in_map(&self) -> Result<(usize, Pose2)> {
        let floor = self.sim().robot.as_ref().map(|r| r.floor).ok_or_else(|| anyhow!("no robot placed"))?;
        Ok((floor, self.truth_on(floor)?))
    }

    /// The last step's output.
    pub fn last_output(&self) -> Option<&Output> {
        self.last.as_ref()
    }

    /// Places the robot at base node `name` (true pose from the simulator's own graph,
    /// facing `yaw`) and gives the robot the map node of that name as its initial guess,
    /// with no yaw (a search over yaw); steps until it has initialised.
    pub fn start_at(&mut self, name: &str, yaw: f64) -> Result<()> {
        {
            let mut sim = self.sim_mut();
            let truth_node = sim.planner.find(name).with_context(|| format!("node {name} in the building"))?;
            let n = &sim.graph.nodes[truth_node];
            let (floor, pos) = (n.floor.0 as usize, n.position);
            let fname = sim.world.floors[floor].name.clone();
            sim.place_robot(&fname, [pos[0], pos[1], yaw])?;
        }
        let floor = self.truth_in_map()?.0;
        let map_node = self.robot.planner().find(name).with_context(|| format!("node {name} in the map"))?;
        let prior = self.robot.graph().nodes[map_node].position;
        self.robot.set_initial_guess(FloorId(floor as u16), prior, None)?;
        self.cycle()?;
        if self.robot.floor().is_none() {
            bail!("could not initialise the robot at {name} (no pose within 1.5 m of the map node fits the scan)");
        }
        Ok(())
    }

    /// One sweep with the robot's own command.
    pub fn cycle(&mut self) -> Result<Option<&Sample>> {
        self.cycle_with(None)
    }

    /// One sweep: the base moves by the robot's last command (or by `teleop`, a test's
    /// override: the robot still steps and localizes), the sensors are cast, the robot
    /// steps, its requests are served, and its estimate is measured.
    pub fn cycle_with(&mut self, teleop: Option<(f64, f64)>) -> Result<Option<&Sample>> {
        let (floor, _) = self.truth_in_map()?;
        // The truth at the sweep's start in every floor's frame: the estimate is measured
        // in the frame of the floor it names (in a car between floors, the one it left).
        let truth_at: Vec<Pose2> = (0..self.truth_t_b_m.len()).map(|k| self.truth_on(k)).collect::<Result<_>>()?;
        let (v, w) = teleop.unwrap_or((self.command.v_mps, self.command.w_rps));
        let before = self.sim().robot.as_ref().map(|r| r.pose).unwrap_or_default();
        self.sim_mut().command(v, w);
        self.advance(self.options.lidar.sweep_s())?;
        self.collect_bank_frames();
        let (after, floor_after) = self.sim().robot.as_ref().map(|r| (r.pose, r.floor)).unwrap_or_default();
        self.distance_m[floor] += (after[0] - before[0]).hypot(after[1] - before[1]);
        let in_car = self.sim().car_under(floor_after, after).is_some();
        match (in_car, self.boarded_at) {
            (true, None) => self.boarded_at = Some(floor),
            (false, Some(k)) => {
                self.rides += usize::from(k != floor_after);
                self.boarded_at = None;
            }
            _ => {}
        }
        let frame = self.frame()?;
        let t = Instant::now();
        let now = self.sim().time;
        let out = self.robot.step(&frame.0, now);
        let step_ms = t.elapsed().as_secs_f64() * 1e3;
        self.step_ms.push(step_ms);
        if let Some(d) = &mut self.desk {
            d.send(&out.center);
        }
        self.command = out.command;
        let time = self.sim().time;
        for e in &out.diagnostics.events {
            if let RobotEvent::Transition { reason, .. } = e {
                if self.trace && matches!(reason, storey_task::Reason::WayBlocked) {
                    eprintln!("way into the car blocked: {}", self.people_near(3.0));
                }
                self.transitions.push((time, e.clone()));
            }
        }
        for r in &out.requests {
            match r {
                Request::Elevator { id, group, request } => self.send(*id, group, request),
                Request::Station(StationRequest::Load) => self.station.asked = true,
                Request::ParcelBox(BoxRequest::Open { parcel }) => match &mut self.desk {
                    Some(d) => d.box_opened(parcel, time),
                    None => bail!("the robot opened its box for {parcel} with no control center attached"),
                },
            }
        }
        self.collect_bank_frames();
        let now_err_m = match out.diagnostics.pose {
            Some(p) => {
                let t = self.truth_on(p.floor.0 as usize)?;
                (p.pose[0] - t[0]).hypot(p.pose[1] - t[1])
            }
            None => f64::INFINITY,
        };
        let sample = out.diagnostics.localization.as_ref().map(|l| {
            let e = l.at_sweep.pose;
            let floor = (l.at_sweep.floor.0 as usize).min(truth_at.len() - 1);
            let truth = truth_at[floor];
            Sample {
                time: l.at_sweep.stamp,
                floor,
                truth,
                estimate: e,
                err_m: (e[0] - truth[0]).hypot(e[1] - truth[1]),
                yaw_err_deg: wrap(e[2] - truth[2]).abs().to_degrees(),
                now_err_m,
                accepted: l.accepted,
                high_confidence: l.confidence == Confidence::High,
                lost: l.lost,
                events: l.events.clone(),
                times: l.times,
                step_ms,
                sim_ms: frame.1,
            }
        });
        if self.trace
            && let Some(s) = &sample
        {
            eprintln!(
                "t {:7.1} f {} v {v:4.2} w {w:5.2} truth ({:7.2},{:7.2},{:6.1}) est ({:7.2},{:7.2},{:6.1}) err {:.3} now {:.3} acc {} lost {} {:.0} ms {:?} {:?}",
                s.time,
                s.floor,
                s.truth[0],
                s.truth[1],
                s.truth[2].to_degrees(),
                s.estimate[0],
                s.estimate[1],
                s.estimate[2].to_degrees(),
                s.err_m,
                s.now_err_m,
                s.accepted,
                s.lost,
                s.step_ms,
                s.events,
                out.diagnostics.events
            );
        }
        if self.trace && out.diagnostics.events.contains(&RobotEvent::ObstacleAhead) {
            eprintln!("blocked: {}", self.people_near(3.0));
        }
        let truth = if self.recorder.is_some() { self.truth_in_map()? } else { (0, [0.0; 3]) };
        if let Some(rec) = &mut self.recorder {
            let err = sample.as_ref().map(|s| (s.err_m, s.yaw_err_deg));
            let m = crate::record::Measured { time, truth, err, step_ms };
            rec.step(&self.robot, &self.truth_t_b_m, &frame.0, &out, &m)?;
        }
        self.last = Some(out);
        Ok(match sample {
            Some(s) => {
                self.samples.push(s);
                self.samples.last()
            }
            None => None,
        })
    }

    /// The manipulator's load, once done, as an event for the robot's next step.
    fn serve_station(&mut self) {
        let now = self.sim().time;
        let st = &mut self.station;
        if st.asked
            && st.pending.is_none()
            && let Some(n) = st.waiting.pop_front()
        {
            st.pending = Some((now + self.options.loading_s, n));
        }
        if let Some((_, parcels)) = st.pending.filter(|p| p.0 <= now) {
            st.pending = None;
            st.asked = false;
            st.loads.push((now, parcels));
            self.events.push(InEvent::Station(StationEvent::Loaded { parcels }));
        }
    }

    /// Attaches the control center: the robot delivers the tours it gives (its link
    /// connects at the next step).
    pub fn attach_desk(&mut self, mut desk: crate::desk::Desk) {
        self.robot.connect_center(&desk.robot_id, &desk.token);
        desk.connect_robot();
        self.desk = Some(desk);
    }

    /// Parcels for the next loads at the station (one entry per load).
    pub fn queue_parcels(&mut self, parcels: usize) {
        self.station.waiting.push_back(parcels);
    }

    /// The images the robot asked for in its last step, rendered now.
    fn camera_images(&mut self) -> Result<Vec<(CameraId, CameraImage)>> {
        let wanted = self.last.as_ref().map(|o| o.cameras.clone()).unwrap_or_default();
        let mut out = Vec::new();
        for id in wanted {
            let model = match id {
                CameraId::Front => self.front_camera.clone(),
                CameraId::Rear => self.rear_camera.clone(),
            };
            let t = Instant::now();
            let im = self.sim.lock().camera_image(&model)?;
            if let (CameraId::Front, Some(s)) = (id, &self.segmenter) {
                s.lock().unwrap_or_else(|e| e.into_inner()).saw(&im);
            }
            self.camera_s += t.elapsed().as_secs_f64();
            self.images += 1;
            out.push((id, CameraImage { stamp: im.stamp, width: im.width, height: im.height, pixels: im.pixels }));
        }
        Ok(out)
    }

    /// The sensor output of the sweep that just ended, as a frame (and the cast time, ms).
    fn frame(&mut self) -> Result<(SensorFrame, f64)> {
        self.serve_station();
        if let Some(d) = &mut self.desk {
            let now = self.sim.lock().time;
            self.events.extend(d.poll(now)?);
        }
        let cameras = self.camera_images()?;
        let t = Instant::now();
        let (lidar, front, rear) = (self.options.lidar.clone(), self.front.clone(), self.rear.clone());
        // A sweep the robot declined is not cast (a real driver's would be dropped).
        let wanted = self.last.as_ref().is_none_or(|o| o.lidar);
        let (scan, front, rear, sim_ms, odometry, imu) = {
            let mut sim = self.sim.lock();
            let scan = if wanted { Some(sim.lidar_scan(&lidar)?) } else { None };
            self.sweeps += usize::from(wanted);
            let now = sim.time;
            let front = laser(now, sim.laser_scan(&front)?);
            let rear = laser(now, sim.laser_scan(&rear)?);
            let sim_ms = t.elapsed().as_secs_f64() * 1e3;
            self.cast_s += sim_ms / 1e3;
            let odometry: Vec<WheelOdometry> = sim
                .take_odometry()
                .into_iter()
                .map(|o| WheelOdometry { stamp: o.stamp, pose: o.pose, v: o.v, w: o.w })
                .collect();
            let imu: Vec<ImuSample> =
                sim.take_imu().into_iter().map(|m| ImuSample { stamp: m.stamp, gyro_z: m.gyro_z }).collect();
            (scan, front, rear, sim_ms, odometry, imu)
        };
        let frame = SensorFrame {
            lidar: scan.map(|s| LidarSweep { stamp: s.stamp, points: s.points, t: s.t }),
            front_laser: Some(front),
            rear_laser: Some(rear),
            odometry: if self.options.wheel_odometry { odometry } else { Vec::new() },
            imu: if self.options.use_imu { imu } else { Vec::new() },
            cameras,
            events: std::mem::take(&mut self.events),
        };
        Ok((frame, sim_ms))
    }

    /// Records every step from now on to the MCAP file `path` (see [`crate::record`]).
    pub fn record_to(&mut self, path: &Path, options: storey_record::RecordOptions) -> Result<()> {
        self.recorder = Some(crate::record::RunRecorder::create(path, &self.robot, options)?);
        Ok(())
    }

    /// Closes the recording, if one is being made: what it holds.
    pub fn finish_recording(&mut self) -> Result<Option<storey_record::Written>> {
        self.recorder.take().map(|r| r.finish()).transpose()
    }

    /// Steps until `done` holds for the robot's state; an error when it is blocked or
    /// `max_s` of simulated time pass.
    pub fn run_until(&mut self, max_s: f64, done: impl Fn(&TaskState) -> bool) -> Result<()> {
        let t0 = self.sim().time;
        while self.sim().time - t0 < max_s {
            self.cycle()?;
            match self.robot.state() {
                s if done(s) => return Ok(()),
                TaskState::Blocked { reason, .. } => bail!("blocked: {reason:?}"),
                _ => {}
            }
        }
        bail!("not done in {max_s} s (state {:?})", self.robot.state())
    }

    /// Steps until the robot is back in the station after its `tours`-th tour: docked
    /// (loading), the tours reported, nothing left to send to the control center; `on_step`
    /// runs after every cycle (a test's or the demo's injected trouble). An error when the
    /// robot is blocked, `on_step` fails, or `max_s` of simulated time pass.
    pub fn run_tours(
        &mut self,
        tours: usize,
        max_s: f64,
        mut on_step: impl FnMut(&mut Harness) -> Result<()>,
    ) -> Result<()> {
        let t0 = self.sim().time;
        while self.sim().time - t0 < max_s {
            self.cycle()?;
            on_step(self)?;
            let docked = matches!(self.robot.state(), TaskState::Docking { phase: DockPhase::Loading, .. });
            if docked && self.robot.deliveries().tours >= tours && self.robot.center_pending() == 0 {
                return Ok(());
            }
            if let TaskState::Blocked { reason, .. } = self.robot.state() {
                bail!("blocked on trip {tours}: {reason:?}");
            }
        }
        bail!("trip {tours} not back in the station within {max_s} s (state {:?})", self.robot.state())
    }

    /// Drives to base node `to` (a room number, `dock`, a node name) on any floor: steps
    /// until the robot has arrived; an error when it is blocked or takes over `max_s`.
    pub fn go_to(&mut self, to: &str) -> Result<()> {
        self.go_to_within(to, 3600.0)
    }

    /// [`Harness::go_to`] with a time limit (s of simulated time).
    pub fn go_to_within(&mut self, to: &str, max_s: f64) -> Result<()> {
        self.robot.go_to(to).with_context(|| format!("destination {to}"))?;
        let node = self.robot.planner().find(to)?;
        let dock = self.robot.graph().nodes[node].kind == storey_map::NodeKind::Dock;
        let t0 = self.sim().time;
        while self.sim().time - t0 < max_s {
            self.cycle()?;
            match self.robot.state() {
                TaskState::Arrived { goal } if goal == to => return Ok(()),
                TaskState::Docking { phase: DockPhase::Loading, .. } if dock => return Ok(()),
                TaskState::Blocked { reason, .. } => bail!("blocked on the way to {to}: {reason:?}"),
                _ => {}
            }
        }
        bail!("did not reach {to} in {max_s} s (state {:?})", self.robot.state())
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

/// The `q`-quantile (0-1) of `values` (nearest rank; 0 when empty).
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    sorted.get(((sorted.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(0.0)
}
