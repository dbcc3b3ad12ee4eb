//! The control center of a simulated day and the people who answer it.
//!
//! [`Desk`] runs the real center ([`storey_center::server::CenterServer`]: its SQLite
//! database in a file, its HTTP server on a socket, the dashboard) on a
//! [`Clock::Manual`] set to the simulation's time, so a simulated day stays deterministic:
//! absent timeouts and recipient notices are handled at step boundaries, the robot's frames
//! are carried in process ([`LocalRobot`], the same handling as the `/robot` WebSocket) and
//! every answer the center gives the robot is in its channel before the next step. The
//! simulated recipients read their notice (the link), wait a seeded time and press the
//! recipient page's button over HTTP (`POST /r/<token>/here` or `/absent`), exactly as a
//! person would; a recipient at the door takes the parcel `take_s` after the box opens.
//! [`Desk::restart`] stops the center and starts it again on the same database (the robot
//! sees its link go down and come back).

use anyhow::{Context, Result, bail};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use storey_center::center::{Center, CenterOptions, TourPlanner};
use storey_center::domain::{Parcel, ParcelState};
use storey_center::server::{CenterServer, Clock, FloorPlan, LocalRobot, ManualClock, Notifier};
use storey_center::store::SqliteStore;
use storey_map::{Bundle, Graph};
use storey_plan::{Planner, PlannerOptions};
use storey_task::{BoxEvent, CenterEvent, InEvent};

/// Orders tours on the building's graph (storey-plan's `order`).
pub struct MapPlanner {
    /// The planner.
    pub planner: Planner,
    /// The node tours start and end at.
    pub station: usize,
}

impl TourPlanner for MapPlanner {
    fn order(&self, rooms: &[String]) -> Vec<usize> {
        let stops: Option<Vec<usize>> = rooms.iter().map(|r| self.planner.find(r).ok()).collect();
        let Some(stops) = stops else { return (0..rooms.len()).collect() };
        match self.planner.order(self.station, &stops) {
            // `order` names graph nodes: map them back to the rooms' positions (a room
            // with two parcels is one node: both parcels go there in turn).
            Ok(t) => {
                let mut out: Vec<usize> = Vec::new();
                for n in &t.order {
                    for (i, s) in stops.iter().enumerate() {
                        if s == n && !out.contains(&i) {
                            out.push(i);
                        }
                    }
                }
                for i in 0..stops.len() {
                    if !out.contains(&i) {
                        out.push(i);
                    }
                }
                out
            }
            Err(_) => (0..rooms.len()).collect(),
        }
    }

    fn has_room(&self, room: &str) -> bool {
        self.planner.find(room).is_ok()
    }
}

/// Each floor's top view (cloud thinned to 5 cm, graph) and where map coordinates land.
pub fn floor_plans(bundle: &Bundle) -> Result<Vec<FloorPlan>> {
    let mut plans = Vec::new();
    for (k, f) in bundle.graph.floors.iter().enumerate() {
        let cloud = bundle.floor_cloud(&f.name)?.unwrap_or_default();
        let thin = if cloud.is_empty() { cloud } else { storey_cloud::voxel_downsample(&cloud, 0.05)? };
        let (img, v) = storey_map::render_floor_view(&bundle.graph, k, &thin);
        plans.push(FloorPlan {
            name: f.name.clone(),
            png: storey_map::png_bytes(&img)?,
            origin_m: v.origin_m,
            px_per_m: v.px_per_m,
            margin_px: v.margin_px,
            width_px: v.width_px,
            height_px: v.height_px,
        });
    }
    Ok(plans)
}

/// What a simulated recipient does when the notice for a parcel comes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Answer {
    /// Presses "I'm at the door" after this many seconds.
    Here(f64),
    /// Presses "Not here" after this many seconds.
    NotHere(f64),
    /// Does not answer (the center's absent timeout decides).
    Silent,
}

/// Settings of the simulated center and its recipients.
#[derive(Clone, Debug)]
pub struct DeskOptions {
    /// The database file (`None`: a new one in a temporary folder).
    pub db: Option<PathBuf>,
    /// Where the center listens (the dashboard, the recipient pages).
    pub listen: SocketAddr,
    /// Seconds the robot waits at a door before the center declares the recipient absent.
    pub absent_timeout_s: f64,
    /// Parcels a tour takes at most.
    pub box_capacity: usize,
    /// Seed of the recipients' behaviour.
    pub seed: u64,
    /// Share of recipients not at home (half say so, half do not answer).
    pub absent_share: f64,
    /// A recipient answers within this range of seconds after the notice.
    pub answer_s: (f64, f64),
    /// Seconds from the box opening to the parcel taken.
    pub take_s: f64,
    /// Seconds before a recipient whose request failed (the center down) tries again.
    pub retry_s: f64,
    /// The center's clock at simulation time 0 (s since 1970; its records and the
    /// dashboard show dates).
    pub epoch_unix_s: f64,
}

impl Default for DeskOptions {
    fn default() -> Self {
        DeskOptions {
            db: None,
            listen: SocketAddr::from(([127, 0, 0, 1], 0)),
            absent_timeout_s: 60.0,
            box_capacity: 8,
            seed: 1,
            absent_share: 0.0,
            answer_s: (5.0, 30.0),
            take_s: 4.0,
            retry_s: 5.0,
            epoch_unix_s: crate::harness::EPOCH_UNIX_S,
        }
    }
}

/// Notices land here (the recipients' phones).
struct Inbox(Arc<Mutex<Vec<String>>>);

impl Notifier for Inbox {
    fn notify(&self, body: &str) -> std::result::Result<(), String> {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).push(body.to_owned());
        Ok(())
    }
}

/// How a day's parcels ended, from the center's database.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct ParcelTally {
    /// Handed over.
    pub delivered: usize,
    /// Brought back after an absent recipient (or an unknown room).
    pub absent_returned: usize,
    /// Neither (still out, or in a state a finished day should not leave it in).
    pub lost: usize,
}

/// The simulated control center (see the module's doc).
pub struct Desk {
    runtime: tokio::runtime::Runtime,
    server: Option<CenterServer>,
    link: Option<LocalRobot>,
    clock: ManualClock,
    db: PathBuf,
    _tmp: Option<tempfile::TempDir>,
    addr: SocketAddr,
    operator_hash: String,
    graph: Graph,
    station: usize,
    plans: Vec<FloorPlan>,
    inbox: Arc<Mutex<Vec<String>>>,
    /// Recipient answers due: (time, link, here, parcel).
    answers: Vec<(f64, String, bool, String)>,
    /// Parcels to be taken out of the open box: (time, parcel).
    taking: Vec<(f64, String)>,
    forced: BTreeMap<String, Answer>,
    reconnect_at: Option<f64>,
    events: Vec<InEvent>,
    rooms: BTreeMap<String, i64>,
    /// Settings.
    pub options: DeskOptions,
    /// The robot's id at the center.
    pub robot_id: String,
    /// The robot's token.
    pub token: String,
    /// The operator's token (the dashboard: `/dashboard?token=…`).
    pub operator_token: String,
    /// What happened, with the simulation time (answers, restarts).
    pub log: Vec<(f64, String)>,
}

fn uniform(seed: u64, key: &str, salt: u64) -> f64 {
    // splitmix64 over the key's bytes: the same parcel gets the same draw on every run.
    let mut h = seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    for b in key.bytes() {
        h = (h ^ u64::from(b)).wrapping_add(0x9E37_79B9_7F4A_7C15);
        h = (h ^ (h >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        h = (h ^ (h >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        h ^= h >> 31;
    }
    (h >> 11) as f64 / (1u64 << 53) as f64
}

impl Desk {
    /// Starts the center over `graph` (rooms checked and tours ordered on it, from the
    /// `station` node), with `plans` for the dashboard, and registers robot `r1`.
    pub fn start(graph: &Graph, station: &str, plans: Vec<FloorPlan>, options: DeskOptions) -> Result<Desk> {
        if !(options.absent_timeout_s.is_finite() && options.absent_timeout_s > 0.0) {
            bail!("absent timeout {}: must be a positive number of seconds", options.absent_timeout_s);
        }
        if !(0.0..=1.0).contains(&options.absent_share) {
            bail!("absent share {}: must be in 0..1", options.absent_share);
        }
        let planner = Planner::new(graph.clone(), &PlannerOptions::default())?;
        let station = planner.find(station).with_context(|| format!("station {station}"))?;
        let (db, tmp) = match &options.db {
            Some(p) => (p.clone(), None),
            None => {
                let t = tempfile::tempdir().context("a temporary folder for the center's database")?;
                (t.path().join("center.sqlite"), Some(t))
            }
        };
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("storey-center")
            .enable_all()
            .build()?;
        let operator = storey_center::random_token().context("no OS randomness for the operator token")?;
        let token = storey_center::random_token().context("no OS randomness for the robot token")?;
        let mut d = Desk {
            runtime,
            server: None,
            link: None,
            clock: ManualClock::default(),
            db,
            _tmp: tmp,
            addr: options.listen,
            operator_hash: storey_center::hash_token(&operator),
            graph: graph.clone(),
            station,
            plans,
            inbox: Arc::new(Mutex::new(Vec::new())),
            answers: Vec::new(),
            taking: Vec::new(),
            forced: BTreeMap::new(),
            reconnect_at: None,
            events: Vec::new(),
            rooms: BTreeMap::new(),
            options,
            robot_id: "r1".into(),
            token,
            operator_token: String::new(),
            log: Vec::new(),
        };
        d.clock.set(d.options.epoch_unix_s);
        d.serve()?;
        let (id, tok) = (d.robot_id.clone(), d.token.clone());
        let t = d.options.epoch_unix_s;
        d.center(|c| c.add_robot(&id, &tok, t))?.context("registering the robot")?;
        d.operator_token = operator;
        Ok(d)
    }

    fn serve(&mut self) -> Result<()> {
        let store = SqliteStore::open(&self.db)?;
        let planner = MapPlanner {
            planner: Planner::new(self.graph.clone(), &PlannerOptions::default())?,
            station: self.station,
        };
        let options = CenterOptions {
            absent_timeout_s: self.options.absent_timeout_s,
            box_capacity: self.options.box_capacity,
            ..CenterOptions::default()
        };
        let center = Center::new(Box::new(store), options, Box::new(planner))?;
        let notifier: Arc<dyn Notifier> = Arc::new(Inbox(self.inbox.clone()));
        let (plans, addr, hash, clock) =
            (self.plans.clone(), self.addr, self.operator_hash.clone(), Clock::Manual(self.clock.clone()));
        let server = self
            .runtime
            .block_on(CenterServer::start_with_clock(center, &hash, notifier, plans, addr, clock))
            .with_context(|| format!("the control center on {addr}"))?;
        // A restart listens where the first start did.
        self.addr = server.url().trim_start_matches("http://").parse().unwrap_or(addr);
        self.server = Some(server);
        Ok(())
    }

    /// `http://ip:port` of the center.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// The database file.
    pub fn db(&self) -> &Path {
        &self.db
    }

    fn center<R>(&self, f: impl FnOnce(&mut Center) -> R) -> Result<R> {
        match &self.server {
            Some(s) => Ok(s.with_center(f)),
            None => bail!("the control center is down"),
        }
    }

    /// Connects the robot (its link says hello at its next step).
    pub fn connect_robot(&mut self) {
        if let Some(s) = &self.server {
            self.link = Some(s.connect_local());
            self.events.push(InEvent::Center(CenterEvent::Connected));
        }
    }

    /// A parcel for the recipient in `room` arrived at the station (an operator enters it)
    /// at simulation time `now`.
    pub fn add_parcel(&mut self, id: &str, room: &str, now: f64) -> Result<()> {
        let recipient = match self.rooms.get(room) {
            Some(&r) => r,
            None => {
                let (name, contact) = (format!("Resident of {room}"), format!("room-{room}@example.org"));
                let t = self.options.epoch_unix_s + now;
                let r = self.center(|c| c.add_recipient(&name, room, &contact, t))??;
                self.rooms.insert(room.to_owned(), r);
                r
            }
        };
        let t = self.options.epoch_unix_s + now;
        self.center(|c| c.add_parcel(id, recipient, t))??;
        Ok(())
    }

    /// What the recipient of `parcel` will do (instead of the seeded draw).
    pub fn force(&mut self, parcel: &str, answer: Answer) {
        self.forced.insert(parcel.to_owned(), answer);
    }

    fn answer_for(&self, parcel: &str) -> Answer {
        if let Some(a) = self.forced.get(parcel) {
            return *a;
        }
        let o = &self.options;
        let after = o.answer_s.0 + (o.answer_s.1 - o.answer_s.0).max(0.0) * uniform(o.seed, parcel, 1);
        let u = uniform(o.seed, parcel, 2);
        if u < o.absent_share / 2.0 {
            Answer::NotHere(after)
        } else if u < o.absent_share {
            Answer::Silent
        } else {
            Answer::Here(after)
        }
    }

    /// Frames the robot sent in its last step (lost when the center is down: the robot
    /// keeps them until acknowledged).
    pub fn send(&mut self, frames: &[String]) {
        if let Some(l) = &mut self.link {
            for f in frames {
                l.send(f);
            }
        }
    }

    /// The robot opened its box for `parcel` at `now`: the recipient takes it.
    pub fn box_opened(&mut self, parcel: &str, now: f64) {
        self.taking.push((now + self.options.take_s, parcel.to_owned()));
    }

    /// Stops the center now and starts it again on the same database `down_s` later.
    pub fn restart(&mut self, now: f64, down_s: f64) -> Result<()> {
        self.link = None;
        self.events.push(InEvent::Center(CenterEvent::Disconnected));
        if let Some(s) = self.server.take() {
            self.runtime.block_on(s.shutdown());
        }
        self.reconnect_at = Some(now + down_s.max(0.0));
        self.log.push((now, format!("center stopped for {down_s} s")));
        Ok(())
    }

    /// Everything due by simulation time `now`: the center's timeouts and notices, the recipients'
    /// answers, parcels taken, the restart's end; the events for the robot's next frame.
    pub fn poll(&mut self, now: f64) -> Result<Vec<InEvent>> {
        self.clock.set(self.options.epoch_unix_s + now);
        if self.reconnect_at.is_some_and(|t| t <= now) {
            self.reconnect_at = None;
            self.serve()?;
            self.connect_robot();
            self.log.push((now, "center started again".into()));
        }
        if let Some(s) = &self.server {
            s.housekeeping();
        }
        let notices: Vec<String> = std::mem::take(&mut *self.inbox.lock().unwrap_or_else(|p| p.into_inner()));
        for n in notices {
            let v: serde_json::Value = serde_json::from_str(&n).context("a notice that is not JSON")?;
            let (Some(link), Some(parcel)) = (v["link"].as_str(), v["parcel"].as_str()) else {
                bail!("a notice without link or parcel: {n}");
            };
            match self.answer_for(parcel) {
                Answer::Here(s) => self.answers.push((now + s, link.to_owned(), true, parcel.to_owned())),
                Answer::NotHere(s) => self.answers.push((now + s, link.to_owned(), false, parcel.to_owned())),
                Answer::Silent => self.log.push((now, format!("{parcel}: the recipient does not answer"))),
            }
        }
        let due: Vec<_> = self.answers.iter().filter(|a| a.0 <= now).cloned().collect();
        self.answers.retain(|a| a.0 > now);
        for (_, link, here, parcel) in due {
            let url = format!("{link}/{}", if here { "here" } else { "absent" });
            match ureq::post(&url).send_empty() {
                Ok(_) => self.log.push((now, format!("{parcel}: {}", if here { "at the door" } else { "not here" }))),
                Err(ureq::Error::StatusCode(code)) => {
                    self.log.push((now, format!("{parcel}: the page refused the answer (HTTP {code})")))
                }
                // The center is down: the recipient tries again a little later.
                Err(e) => {
                    self.log.push((now, format!("{parcel}: the page did not load ({e}); trying again")));
                    self.answers.push((now + self.options.retry_s, link, here, parcel));
                }
            }
        }
        let taken: Vec<_> = self.taking.iter().filter(|t| t.0 <= now).map(|t| t.1.clone()).collect();
        self.taking.retain(|t| t.0 > now);
        for parcel in taken {
            self.log.push((now, format!("{parcel}: taken out of the box")));
            self.events.push(InEvent::ParcelBox(BoxEvent::Taken { parcel }));
        }
        if let Some(l) = &mut self.link {
            self.events.extend(l.receive().into_iter().map(|f| InEvent::Center(CenterEvent::Frame(f))));
        }
        Ok(std::mem::take(&mut self.events))
    }

    /// The parcels as the center's database has them.
    pub fn parcels(&self) -> Result<Vec<Parcel>> {
        Ok(self.center(|c| c.store.parcels())??)
    }

    /// The center's audit log.
    pub fn audit(&self) -> Result<Vec<storey_center::domain::AuditEntry>> {
        Ok(self.center(|c| c.store.audit(0))??)
    }

    /// How the parcels ended.
    pub fn tally(&self) -> Result<ParcelTally> {
        let mut t = ParcelTally::default();
        for p in self.parcels()? {
            match p.state {
                ParcelState::Delivered => t.delivered += 1,
                ParcelState::Returned => t.absent_returned += 1,
                _ => t.lost += 1,
            }
        }
        Ok(t)
    }
}
