//! The control center's logic between the store and the wire, without transport: robot
//! messages in, replies and instructions out; recipients' answers; the absent timeout; the
//! notifications queued for recipients. Every state change goes through one
//! [`Store::apply`] (one transaction) before anything is acknowledged.

use crate::domain::{Parcel, ParcelState};
use crate::link::{CenterMsg, Envelope, RobotMsg, Stop};
use crate::store::{Applied, Change, Store, StoreError};
use serde_json::json;
use std::collections::BTreeMap;

/// Settings.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CenterOptions {
    /// Seconds a robot waits at a door for the recipient before the parcel is absent.
    pub absent_timeout_s: f64,
    /// Seconds a recipient link is valid.
    pub link_lifetime_s: f64,
    /// Parcels one robot carries at most (its box).
    pub box_capacity: usize,
    /// Base URL of recipient links (`http://host:port`); empty: the server's own address.
    pub public_url: String,
    /// Attempts to hand a notice to the notifier before it is marked failed.
    pub notify_attempts: u32,
    /// First retry delay (s), doubled per attempt.
    pub notify_backoff_s: f64,
    /// A connection must send a whole request head within this many seconds of being
    /// accepted (and of its previous response); slower ones are cut off.
    pub header_timeout_s: f64,
}

impl Default for CenterOptions {
    fn default() -> Self {
        CenterOptions {
            absent_timeout_s: 120.0,
            link_lifetime_s: 3600.0,
            box_capacity: 4,
            public_url: String::new(),
            notify_attempts: 8,
            notify_backoff_s: 1.0,
            header_timeout_s: 10.0,
        }
    }
}

/// Orders a tour's rooms (storey-plan's `order` over the building's graph, or as given).
pub trait TourPlanner: Send {
    /// The rooms in the order to visit them, starting and ending at the station.
    fn order(&self, rooms: &[String]) -> Vec<usize>;
    /// Whether the building has this room.
    fn has_room(&self, room: &str) -> bool;
}

/// Rooms visited in the order given (no map).
pub struct AsGiven;

impl TourPlanner for AsGiven {
    fn order(&self, rooms: &[String]) -> Vec<usize> {
        (0..rooms.len()).collect()
    }
    fn has_room(&self, _room: &str) -> bool {
        true
    }
}

/// A reply to a robot and instructions for robots.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Outcome {
    /// Messages to send, by robot id, in order.
    pub to_robots: Vec<(String, CenterMsg)>,
}

/// Why a request of the operator, a robot or a recipient was refused (a 4xx).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CenterError {
    /// Bad input.
    #[error("{0}")]
    Invalid(String),
    /// Not allowed (a robot acting on another's parcel, a bad token).
    #[error("{0}")]
    Forbidden(String),
    /// The store refused or failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The machine failed us (no randomness for a token).
    #[error("internal: {0}")]
    Internal(String),
}

impl CenterError {
    /// The HTTP status of this error.
    pub fn status(&self) -> u16 {
        match self {
            CenterError::Invalid(_) | CenterError::Store(StoreError::OutOfRange { .. }) => 400,
            CenterError::Forbidden(_) => 403,
            CenterError::Store(StoreError::NotFound { .. }) => 404,
            CenterError::Store(StoreError::Exists { .. } | StoreError::Transition { .. }) => 409,
            CenterError::Store(StoreError::NotYours { .. }) => 403,
            CenterError::Store(_) | CenterError::Internal(_) => 500,
        }
    }
}

/// The largest robot sequence number the center accepts (the database keeps them as
/// 64-bit signed integers): 2^63 − 1, nine quintillion messages.
pub const MAX_SEQ: u64 = i64::MAX as u64;

/// 128 random bits from the operating system, hex: tokens and recipient links (`None`
/// if the OS has no randomness to give, which is then an error, never a weak token).
pub fn random_token() -> Option<String> {
    let mut b = [0u8; 16];
    getrandom::fill(&mut b).ok()?;
    Some(b.iter().map(|x| format!("{x:02x}")).collect())
}

/// SHA-256 of a token, hex (tokens are stored only as hashes).
pub fn hash_token(token: &str) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(token.as_bytes()).iter().map(|b| format!("{b:02x}")).collect()
}

/// What follows a robot message once its changes are committed.
enum After {
    /// Send the tour.
    Tour(Vec<Stop>),
    /// Wait for the recipient of this parcel until the deadline.
    Wait(String, f64),
    /// The parcel is off the robot's hands.
    Done(String),
    /// Nothing.
    Nothing,
}

/// The control center.
pub struct Center {
    /// The store.
    pub store: Box<dyn Store>,
    /// Settings.
    pub options: CenterOptions,
    planner: Box<dyn TourPlanner>,
    /// Parcels waiting at a door: parcel → (robot, deadline).
    waiting: BTreeMap<String, (String, f64)>,
}

/// A parcel as a tour stop.
fn stop(p: &Parcel, recipients: &[crate::domain::Recipient]) -> Stop {
    let r = recipients.iter().find(|r| r.id == p.recipient);
    Stop {
        parcel: p.id.clone(),
        room: r.map(|r| r.room.clone()).unwrap_or_default(),
        recipient: r.map(|r| r.name.clone()).unwrap_or_default(),
    }
}

fn check_id(what: &str, s: &str) -> Result<(), CenterError> {
    if s.is_empty() || s.len() > 64 || !s.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)) {
        return Err(CenterError::Invalid(format!("{what} `{s}`: 1-64 characters of A-Z a-z 0-9 - _ .")));
    }
    Ok(())
}

fn check_text(what: &str, s: &str, max: usize) -> Result<(), CenterError> {
    if s.trim().is_empty() || s.chars().count() > max || s.chars().any(char::is_control) {
        return Err(CenterError::Invalid(format!("{what}: 1-{max} printable characters")));
    }
    Ok(())
}

impl Center {
    /// A center over `store`, ordering tours with `planner`.
    pub fn new(
        store: Box<dyn Store>,
        options: CenterOptions,
        planner: Box<dyn TourPlanner>,
    ) -> Result<Center, CenterError> {
        let t = options.header_timeout_s;
        if !(t.is_finite() && (0.01..=600.0).contains(&t)) {
            return Err(CenterError::Invalid(format!("header_timeout_s: {t} is not in [0.01, 600] s")));
        }
        let mut c = Center { store, options, planner, waiting: BTreeMap::new() };
        c.recover()?;
        Ok(c)
    }

    /// After a restart: the parcels at a door wait again, from now.
    fn recover(&mut self) -> Result<(), CenterError> {
        let tours = self.store.tours()?;
        for p in self.store.parcels()? {
            if p.state == ParcelState::Arrived
                && let Some(t) = tours.iter().find(|t| Some(t.id) == p.tour)
            {
                self.waiting.insert(p.id.clone(), (t.robot.clone(), p.updated_s + self.options.absent_timeout_s));
            }
        }
        Ok(())
    }

    /// Adds a recipient (operator).
    pub fn add_recipient(&mut self, name: &str, room: &str, contact: &str, now: f64) -> Result<i64, CenterError> {
        check_text("name", name, 100)?;
        check_text("contact", contact, 200)?;
        check_id("room", room)?;
        if !self.planner.has_room(room) {
            return Err(CenterError::Invalid(format!("room `{room}` is not in the building's map")));
        }
        let c = Change::AddRecipient { name: name.into(), room: room.into(), contact: contact.into() };
        match self.store.apply(None, &[c], now, "operator")? {
            Applied::Done { ids, .. } => ids.first().copied().ok_or_else(|| CenterError::Invalid("no id".into())),
            Applied::Duplicate => Err(CenterError::Invalid("duplicate".into())),
        }
    }

    /// Adds a parcel (operator).
    pub fn add_parcel(&mut self, id: &str, recipient: i64, now: f64) -> Result<(), CenterError> {
        check_id("parcel id", id)?;
        self.store.apply(None, &[Change::AddParcel { id: id.into(), recipient }], now, "operator")?;
        Ok(())
    }

    /// Registers a robot with a token (operator).
    pub fn add_robot(&mut self, id: &str, token: &str, now: f64) -> Result<(), CenterError> {
        check_id("robot id", id)?;
        self.store.apply(
            None,
            &[Change::AddRobot { id: id.into(), token_hash: hash_token(token) }],
            now,
            "operator",
        )?;
        Ok(())
    }

    /// Cancels a parcel that has not left (operator).
    pub fn cancel(&mut self, id: &str, now: f64) -> Result<(), CenterError> {
        let c = Change::Parcel { id: id.into(), to: ParcelState::Cancelled, robot: None };
        self.store.apply(None, &[c], now, "operator cancel")?;
        Ok(())
    }

    /// Whether `token` is robot `robot`'s.
    pub fn robot_token_ok(&self, robot: &str, token: &str) -> Result<bool, CenterError> {
        Ok(self.store.robot_token(robot)?.is_some_and(|h| h == hash_token(token)))
    }

    /// What a robot should be told when it (re)connects: where to continue numbering, and
    /// the instructions already decided for its parcels at doors.
    pub fn welcome(&self, robot: &str) -> Result<Vec<CenterMsg>, CenterError> {
        let mut out = vec![CenterMsg::Welcome { last_seq: self.store.last_seq(robot)? }];
        out.extend(self.open_tour(robot)?);
        Ok(out)
    }

    /// The robot's open tour and the decisions taken for its parcels at doors: what a robot
    /// that lost its connection (or the center that restarted) may have missed.
    fn open_tour(&self, robot: &str) -> Result<Vec<CenterMsg>, CenterError> {
        let mut out = Vec::new();
        let Some(tour) = self.store.tours()?.into_iter().find(|t| t.robot == robot && t.state == "open") else {
            return Ok(out);
        };
        let parcels = self.store.parcels()?;
        let recipients = self.store.recipients()?;
        let stops = tour
            .parcels
            .iter()
            .filter_map(|id| parcels.iter().find(|p| &p.id == id))
            .map(|p| stop(p, &recipients))
            .collect();
        out.push(CenterMsg::Tour { tour: tour.id, stops });
        for id in &tour.parcels {
            let Some(p) = parcels.iter().find(|p| &p.id == id) else { continue };
            match p.state {
                ParcelState::Absent => out.push(CenterMsg::RecipientAbsent { parcel: p.id.clone() }),
                ParcelState::Arrived if self.store.links_of(&p.id)?.iter().any(|l| l.used_s.is_some()) => {
                    out.push(CenterMsg::OpenBox { parcel: p.id.clone() })
                }
                _ => {}
            }
        }
        Ok(out)
    }

    /// Applies one robot message (already authenticated as `env.robot`).
    pub fn robot_message(&mut self, env: &Envelope, now: f64) -> Result<Outcome, CenterError> {
        let robot = env.robot.clone();
        if env.seq > MAX_SEQ {
            // Refused before any work, as the store would refuse it (never stored wrapped:
            // that would be a duplicate of every later message, silent loss).
            return Err(StoreError::OutOfRange { field: "seq", value: env.seq }.into());
        }
        let cause = format!("robot {robot} seq {}", env.seq);
        let parcel_to = |id: &str, to| Change::Parcel { id: id.into(), to, robot: Some(robot.clone()) };
        let mut extra = Vec::new();
        let (changes, after): (Vec<Change>, After) = match &env.msg {
            RobotMsg::Hello { .. } => return Err(CenterError::Invalid("hello is only the first message".into())),
            RobotMsg::Departure => self.departure(&robot)?,
            RobotMsg::Arrived { parcel } => self.arrival(&robot, parcel, now)?,
            RobotMsg::Delivered { parcel } | RobotMsg::Returned { parcel } => {
                let to = if matches!(env.msg, RobotMsg::Delivered { .. }) {
                    ParcelState::Delivered
                } else {
                    ParcelState::Returned
                };
                let mut ch = vec![parcel_to(parcel, to)];
                // The tour closes with its last parcel.
                if let Some(p) = self.store.parcel(parcel)?
                    && let Some(tid) = p.tour
                {
                    let others_final = self
                        .store
                        .parcels()?
                        .iter()
                        .filter(|q| q.tour == Some(tid) && q.id != *parcel)
                        .all(|q| q.state.is_final());
                    if others_final {
                        ch.push(Change::CloseTour { id: tid });
                        extra.push(Change::RobotStatus {
                            id: robot.clone(),
                            state: "returning".into(),
                            floor: None,
                            pose: None,
                            battery: None,
                        });
                    }
                }
                ch.append(&mut extra);
                (ch, After::Done(parcel.clone()))
            }
            RobotMsg::Position { floor, x, y, yaw, battery, state } => {
                if ![x, y, yaw].iter().all(|v| v.is_finite()) || battery.is_some_and(|b| !(0.0..=1.0).contains(&b)) {
                    return Err(CenterError::Invalid("position: finite x, y, yaw and a battery in 0..1".into()));
                }
                check_text("floor", floor, 16)?;
                check_text("state", state, 32)?;
                let ch = vec![Change::RobotStatus {
                    id: robot.clone(),
                    state: state.clone(),
                    floor: Some(floor.clone()),
                    pose: Some([*x, *y, *yaw]),
                    battery: *battery,
                }];
                (ch, After::Nothing)
            }
        };
        let mut out = Outcome::default();
        match self.store.apply(Some((&robot, env.seq)), &changes, now, &cause)? {
            Applied::Duplicate => {
                out.to_robots.push((robot.clone(), CenterMsg::Ack { seq: env.seq, duplicate: true }));
                // A resent departure (its answer was lost) gets its tour again.
                if matches!(env.msg, RobotMsg::Departure) {
                    out.to_robots.extend(self.open_tour(&robot)?.into_iter().take(1).map(|m| (robot.clone(), m)));
                }
            }
            Applied::Done { ids, .. } => {
                out.to_robots.push((robot.clone(), CenterMsg::Ack { seq: env.seq, duplicate: false }));
                match after {
                    After::Tour(stops) => {
                        let tour = ids.first().copied().unwrap_or(0);
                        out.to_robots.push((robot.clone(), CenterMsg::Tour { tour, stops }));
                    }
                    After::Wait(parcel, deadline) => {
                        self.waiting.insert(parcel, (robot.clone(), deadline));
                    }
                    After::Done(parcel) => {
                        self.waiting.remove(&parcel);
                    }
                    After::Nothing => {}
                }
            }
        }
        Ok(out)
    }

    /// A departing robot's tour: the waiting parcels (as many as its box holds) in the
    /// planned order, loaded and en route.
    fn departure(&self, robot: &str) -> Result<(Vec<Change>, After), CenterError> {
        let recipients = self.store.recipients()?;
        let mut waiting: Vec<Parcel> =
            self.store.parcels()?.into_iter().filter(|p| p.state == ParcelState::Received).collect();
        waiting.truncate(self.options.box_capacity);
        let rooms: Vec<String> = waiting
            .iter()
            .map(|p| recipients.iter().find(|r| r.id == p.recipient).map(|r| r.room.clone()).unwrap_or_default())
            .collect();
        let order = self.planner.order(&rooms);
        let ordered: Vec<&Parcel> = order.iter().filter_map(|&i| waiting.get(i)).collect();
        let ids: Vec<String> = ordered.iter().map(|p| p.id.clone()).collect();
        let stops: Vec<Stop> = ordered.iter().map(|p| stop(p, &recipients)).collect();
        let mut ch = vec![Change::RobotStatus {
            id: robot.to_string(),
            state: "touring".into(),
            floor: None,
            pose: None,
            battery: None,
        }];
        if !ids.is_empty() {
            ch.push(Change::NewTour { robot: robot.to_string(), parcels: ids.clone() });
            ch.extend(ids.iter().map(|p| Change::Parcel {
                id: p.clone(),
                to: ParcelState::EnRoute,
                robot: Some(robot.to_string()),
            }));
        }
        Ok((ch, After::Tour(stops)))
    }

    /// A robot at a door: the parcel arrived, a single-use link made, the recipient's
    /// notice queued.
    fn arrival(&self, robot: &str, parcel: &str, now: f64) -> Result<(Vec<Change>, After), CenterError> {
        // A single-use, unguessable, expiring link for the recipient.
        let token = crate::random_token().ok_or_else(|| CenterError::Internal("no OS randomness".into()))?;
        let link = format!("{}/r/{token}", self.options.public_url.trim_end_matches('/'));
        let (name, contact, room) = self
            .store
            .parcel(parcel)?
            .and_then(|p| self.store.recipients().ok()?.into_iter().find(|r| r.id == p.recipient))
            .map(|r| (r.name, r.contact, r.room))
            .unwrap_or_default();
        let body = json!({
            "to": contact,
            "text": format!("{name}: your parcel {parcel} is at the door of {room}. Tell the robot: {link}"),
            "link": link,
            "parcel": parcel,
        })
        .to_string();
        let ch = vec![
            Change::Parcel { id: parcel.to_string(), to: ParcelState::Arrived, robot: Some(robot.to_string()) },
            Change::AddLink {
                token_hash: hash_token(&token),
                parcel: parcel.to_string(),
                expires_s: now + self.options.link_lifetime_s,
            },
            Change::Outbox { parcel: parcel.to_string(), body },
        ];
        Ok((ch, After::Wait(parcel.to_string(), now + self.options.absent_timeout_s)))
    }

    /// A recipient's answer through their link: at the door (`here`) or not.
    pub fn recipient_answer(&mut self, token: &str, here: bool, now: f64) -> Result<Outcome, CenterError> {
        let hash = hash_token(token);
        let info = self.store.link(&hash)?.ok_or_else(|| CenterError::Forbidden("unknown link".into()))?;
        if info.used_s.is_some() {
            return Err(CenterError::Forbidden("this link has been used".into()));
        }
        if info.expires_s <= now {
            return Err(CenterError::Forbidden("this link has expired".into()));
        }
        let Some((robot, _)) = self.waiting.get(&info.parcel).cloned() else {
            return Err(CenterError::Invalid("the robot is no longer waiting with this parcel".into()));
        };
        let mut changes = vec![Change::UseLink { token_hash: hash }];
        if !here {
            changes.push(Change::Parcel { id: info.parcel.clone(), to: ParcelState::Absent, robot: None });
        }
        self.store.apply(None, &changes, now, if here { "recipient: at the door" } else { "recipient: not here" })?;
        self.waiting.remove(&info.parcel);
        let msg = if here {
            CenterMsg::OpenBox { parcel: info.parcel }
        } else {
            CenterMsg::RecipientAbsent { parcel: info.parcel }
        };
        Ok(Outcome { to_robots: vec![(robot, msg)] })
    }

    /// The parcel a link is for, and whether it can still be used.
    pub fn link_state(&self, token: &str, now: f64) -> Result<(String, bool), CenterError> {
        let info = self.store.link(&hash_token(token))?.ok_or_else(|| CenterError::Forbidden("unknown link".into()))?;
        Ok((
            info.parcel.clone(),
            info.used_s.is_none() && info.expires_s > now && self.waiting.contains_key(&info.parcel),
        ))
    }

    /// Parcels whose recipient did not answer in time become absent.
    pub fn tick(&mut self, now: f64) -> Result<Outcome, CenterError> {
        let due: Vec<(String, String)> =
            self.waiting.iter().filter(|(_, (_, d))| *d <= now).map(|(p, (r, _))| (p.clone(), r.clone())).collect();
        let mut out = Outcome::default();
        for (parcel, robot) in due {
            let c = Change::Parcel { id: parcel.clone(), to: ParcelState::Absent, robot: None };
            self.store.apply(None, &[c], now, "absent timeout")?;
            self.waiting.remove(&parcel);
            out.to_robots.push((robot, CenterMsg::RecipientAbsent { parcel }));
        }
        Ok(out)
    }
}
