//! Storage behind a small trait: queries, and [`Store::apply`], which validates and writes a
//! batch of [`Change`]s with their audit lines in one transaction (and, for a robot's
//! message, records its sequence number there too, so a resent message is recognised and
//! never applied twice). [`SqliteStore`] is the embedded default (WAL, migrations in code);
//! a PostgreSQL store for fleets implements the same trait.

use crate::domain::{AuditEntry, Parcel, ParcelState, Recipient, RobotRecord, Tour};
use rusqlite::{Connection, OptionalExtension, params};
use std::path::Path;

/// Why a change was refused or the store failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StoreError {
    /// No such entity.
    #[error("{entity} `{id}` does not exist")]
    NotFound {
        /// `parcel`, `recipient`, `robot`, `tour`.
        entity: &'static str,
        /// Its id.
        id: String,
    },
    /// The id is taken.
    #[error("{entity} `{id}` already exists")]
    Exists {
        /// Entity.
        entity: &'static str,
        /// Id.
        id: String,
    },
    /// A state change the domain forbids.
    #[error("parcel `{id}` is {from} and cannot become {to}")]
    Transition {
        /// Parcel.
        id: String,
        /// Its state.
        from: &'static str,
        /// The state asked for.
        to: &'static str,
    },
    /// A robot acting on a parcel that is not on its tour.
    #[error("parcel `{parcel}` is not on a tour of robot `{robot}`")]
    NotYours {
        /// Parcel.
        parcel: String,
        /// Robot.
        robot: String,
    },
    /// A number the database cannot keep (a robot's sequence number past 2^63 − 1).
    #[error("{field} {value} exceeds {max}, the largest the store keeps", max = i64::MAX)]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// The number.
        value: u64,
    },
    /// The database failed.
    #[error("database {path}: {source}")]
    Db {
        /// The file.
        path: String,
        /// The cause.
        source: rusqlite::Error,
    },
}

/// Shorthand.
pub type StoreResult<T> = Result<T, StoreError>;

/// One change, validated and audited by [`Store::apply`].
#[derive(Clone, Debug, PartialEq)]
pub enum Change {
    /// A new recipient (its id is returned in [`Applied::ids`]).
    AddRecipient {
        /// Name.
        name: String,
        /// Room.
        room: String,
        /// Contact.
        contact: String,
    },
    /// A new parcel for a recipient, `received`.
    AddParcel {
        /// Id.
        id: String,
        /// Recipient id.
        recipient: i64,
    },
    /// A new robot with the hash of its token.
    AddRobot {
        /// Id.
        id: String,
        /// SHA-256 of its token, hex.
        token_hash: String,
    },
    /// A parcel changes state (checked by [`ParcelState::can_become`]); with `robot`, only
    /// if the parcel is on an open tour of that robot.
    Parcel {
        /// Parcel.
        id: String,
        /// New state.
        to: ParcelState,
        /// The robot acting, if a robot.
        robot: Option<String>,
    },
    /// A tour for a robot: the parcels (each `received`) become `loaded` on it, in order.
    NewTour {
        /// Robot.
        robot: String,
        /// Parcels in order.
        parcels: Vec<String>,
    },
    /// A tour is finished.
    CloseTour {
        /// Tour id.
        id: i64,
    },
    /// What a robot reports about itself.
    RobotStatus {
        /// Robot.
        id: String,
        /// State word.
        state: String,
        /// Floor.
        floor: Option<String>,
        /// Pose.
        pose: Option<[f64; 3]>,
        /// Battery.
        battery: Option<f64>,
    },
    /// A message for a recipient, queued for the notifier.
    Outbox {
        /// Parcel.
        parcel: String,
        /// Body (JSON).
        body: String,
    },
    /// An outbox message was sent (or failed for good, or is retried at `next_s`).
    OutboxResult {
        /// Message id.
        id: i64,
        /// `sent`, `failed` or `pending`.
        state: String,
        /// Error text, on failure.
        error: Option<String>,
        /// When to try again.
        next_s: f64,
    },
    /// A recipient link (the SHA-256 of its token) for a parcel, valid until `expires_s`.
    AddLink {
        /// Token hash.
        token_hash: String,
        /// Parcel.
        parcel: String,
        /// Expiry (s since 1970).
        expires_s: f64,
    },
    /// A setting of the center (`operator_token_sha256`, …), set or replaced.
    SetMeta {
        /// Key.
        key: String,
        /// Value.
        value: String,
    },
    /// A recipient link is used (refused when used before or expired).
    UseLink {
        /// Token hash.
        token_hash: String,
    },
}

/// What [`Store::apply`] did.
#[derive(Clone, Debug, PartialEq)]
pub enum Applied {
    /// Written; ids of what was created (recipients, tours, outbox messages), in order, and
    /// the parcel of a used link.
    Done {
        /// New ids.
        ids: Vec<i64>,
        /// Parcel of a used link.
        link_parcel: Option<String>,
    },
    /// The robot's message had a sequence number already applied: nothing written.
    Duplicate,
}

/// An outbox message.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, utoipa::ToSchema)]
pub struct OutboxEntry {
    /// Id.
    pub id: i64,
    /// Parcel.
    pub parcel: String,
    /// Body (JSON).
    pub body: String,
    /// `pending`, `sent`, `failed`.
    pub state: String,
    /// Attempts so far.
    pub attempts: i64,
    /// Next attempt (s since 1970).
    pub next_s: f64,
    /// Last error.
    pub error: Option<String>,
}

/// A link's state, for the recipient page.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkInfo {
    /// Parcel.
    pub parcel: String,
    /// Expiry.
    pub expires_s: f64,
    /// When used.
    pub used_s: Option<f64>,
}

/// The control center's storage.
pub trait Store: Send {
    /// Validates and writes `changes` at time `t_s` for `cause` in one transaction; with
    /// `seq = Some((robot, n))`, first checks that `n` is above the robot's last applied
    /// number (else [`Applied::Duplicate`]) and records it.
    fn apply(&mut self, seq: Option<(&str, u64)>, changes: &[Change], t_s: f64, cause: &str) -> StoreResult<Applied>;
    /// Every recipient.
    fn recipients(&self) -> StoreResult<Vec<Recipient>>;
    /// Every parcel.
    fn parcels(&self) -> StoreResult<Vec<Parcel>>;
    /// One parcel.
    fn parcel(&self, id: &str) -> StoreResult<Option<Parcel>>;
    /// Every robot.
    fn robots(&self) -> StoreResult<Vec<RobotRecord>>;
    /// A robot's token hash.
    fn robot_token(&self, id: &str) -> StoreResult<Option<String>>;
    /// The last sequence number applied for a robot.
    fn last_seq(&self, robot: &str) -> StoreResult<u64>;
    /// Every tour.
    fn tours(&self) -> StoreResult<Vec<Tour>>;
    /// The audit log after line `after`.
    fn audit(&self, after: i64) -> StoreResult<Vec<AuditEntry>>;
    /// The newest `n` audit lines, newest first.
    fn audit_tail(&self, n: usize) -> StoreResult<Vec<AuditEntry>>;
    /// The outbox.
    fn outbox(&self) -> StoreResult<Vec<OutboxEntry>>;
    /// Pending outbox messages due at `now`.
    fn outbox_due(&self, now: f64) -> StoreResult<Vec<OutboxEntry>>;
    /// A link by token hash.
    fn link(&self, token_hash: &str) -> StoreResult<Option<LinkInfo>>;
    /// Every link made for a parcel.
    fn links_of(&self, parcel: &str) -> StoreResult<Vec<LinkInfo>>;
    /// A setting.
    fn meta(&self, key: &str) -> StoreResult<Option<String>>;
}

/// Schema, one step per version (applied in order, each in a transaction).
const MIGRATIONS: &[&str] = &[
    "CREATE TABLE recipients (id INTEGER PRIMARY KEY, name TEXT NOT NULL, room TEXT NOT NULL, contact TEXT NOT NULL);
     CREATE TABLE parcels (id TEXT PRIMARY KEY, recipient INTEGER NOT NULL REFERENCES recipients(id),
        state TEXT NOT NULL, tour INTEGER, updated_s REAL NOT NULL);
     CREATE TABLE robots (id TEXT PRIMARY KEY, token_hash TEXT NOT NULL, state TEXT NOT NULL, floor TEXT,
        x REAL, y REAL, yaw REAL, battery REAL, seen_s REAL, last_seq INTEGER NOT NULL DEFAULT 0);
     CREATE TABLE tours (id INTEGER PRIMARY KEY, robot TEXT NOT NULL REFERENCES robots(id), state TEXT NOT NULL);
     CREATE TABLE tour_stops (tour INTEGER NOT NULL REFERENCES tours(id), idx INTEGER NOT NULL, parcel TEXT NOT NULL,
        PRIMARY KEY (tour, idx));
     CREATE TABLE audit (id INTEGER PRIMARY KEY, t_s REAL NOT NULL, entity TEXT NOT NULL, entity_id TEXT NOT NULL,
        from_state TEXT NOT NULL, to_state TEXT NOT NULL, cause TEXT NOT NULL);
     CREATE TABLE outbox (id INTEGER PRIMARY KEY, parcel TEXT NOT NULL, body TEXT NOT NULL, state TEXT NOT NULL,
        attempts INTEGER NOT NULL DEFAULT 0, next_s REAL NOT NULL, error TEXT);
     CREATE TABLE links (token_hash TEXT PRIMARY KEY, parcel TEXT NOT NULL, expires_s REAL NOT NULL, used_s REAL);",
    "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);",
];

/// The embedded SQLite store.
pub struct SqliteStore {
    db: Connection,
    path: String,
}

impl SqliteStore {
    /// Opens (or creates) the database at `path`, in WAL mode, migrated to the latest schema.
    pub fn open(path: &Path) -> StoreResult<SqliteStore> {
        let name = path.display().to_string();
        let db = Connection::open(path).map_err(|source| StoreError::Db { path: name.clone(), source })?;
        let mut s = SqliteStore { db, path: name };
        s.init()?;
        Ok(s)
    }

    /// An in-memory database (tests).
    pub fn memory() -> StoreResult<SqliteStore> {
        let db = Connection::open_in_memory().map_err(|source| StoreError::Db { path: ":memory:".into(), source })?;
        let mut s = SqliteStore { db, path: ":memory:".into() };
        s.init()?;
        Ok(s)
    }

    /// Every row of `sql` with `args`, mapped by `f`.
    fn rows<T, P: rusqlite::Params>(
        &self,
        sql: &str,
        args: P,
        f: fn(&rusqlite::Row<'_>) -> rusqlite::Result<T>,
    ) -> StoreResult<Vec<T>> {
        let mut st = self.db.prepare(sql).map_err(self.e())?;
        let rows = st.query_map(args, f);
        rows.and_then(Iterator::collect).map_err(self.e())
    }

    fn e(&self) -> impl Fn(rusqlite::Error) -> StoreError + '_ {
        |source| StoreError::Db { path: self.path.clone(), source }
    }

    fn init(&mut self) -> StoreResult<()> {
        let path = self.path.clone();
        let e = |source| StoreError::Db { path: path.clone(), source };
        self.db.pragma_update(None, "journal_mode", "WAL").map_err(e)?;
        // Every commit reaches the disk before its acknowledgement goes out.
        self.db.pragma_update(None, "synchronous", "FULL").map_err(e)?;
        self.db.pragma_update(None, "foreign_keys", "ON").map_err(e)?;
        let version: i64 = self.db.pragma_query_value(None, "user_version", |r| r.get(0)).map_err(e)?;
        for (v, sql) in MIGRATIONS.iter().enumerate().skip(version.max(0) as usize) {
            let tx = self.db.transaction().map_err(e)?;
            tx.execute_batch(sql).map_err(e)?;
            tx.pragma_update(None, "user_version", v as i64 + 1).map_err(e)?;
            tx.commit().map_err(e)?;
        }
        Ok(())
    }
}

fn audit(
    tx: &rusqlite::Transaction<'_>,
    t: f64,
    entity: &str,
    id: &str,
    from: &str,
    to: &str,
    cause: &str,
) -> rusqlite::Result<()> {
    tx.execute(
        "INSERT INTO audit (t_s, entity, entity_id, from_state, to_state, cause) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
        params![t, entity, id, from, to, cause],
    )
    .map(|_| ())
}

/// A domain refusal inside a transaction (rolled back by the caller).
enum Fail {
    Domain(StoreError),
    Db(rusqlite::Error),
}

impl From<rusqlite::Error> for Fail {
    fn from(e: rusqlite::Error) -> Fail {
        Fail::Db(e)
    }
}

fn apply_one(
    tx: &rusqlite::Transaction<'_>,
    c: &Change,
    t: f64,
    cause: &str,
    ids: &mut Vec<i64>,
    link_parcel: &mut Option<String>,
) -> Result<(), Fail> {
    let parcel_state = |id: &str| -> Result<(ParcelState, Option<i64>), Fail> {
        let row: Option<(String, Option<i64>)> = tx
            .query_row("SELECT state, tour FROM parcels WHERE id = ?1", [id], |r| Ok((r.get(0)?, r.get(1)?)))
            .optional()?;
        let (s, tour) = row.ok_or_else(|| Fail::Domain(StoreError::NotFound { entity: "parcel", id: id.into() }))?;
        Ok((ParcelState::parse(&s).unwrap_or(ParcelState::Received), tour))
    };
    let set = |id: &str, from: ParcelState, to: ParcelState, tour: Option<i64>| -> Result<(), Fail> {
        if !from.can_become(to) {
            return Err(Fail::Domain(StoreError::Transition { id: id.into(), from: from.as_str(), to: to.as_str() }));
        }
        tx.execute(
            "UPDATE parcels SET state = ?2, tour = ?3, updated_s = ?4 WHERE id = ?1",
            params![id, to.as_str(), tour, t],
        )?;
        audit(tx, t, "parcel", id, from.as_str(), to.as_str(), cause)?;
        Ok(())
    };
    match c {
        Change::AddRecipient { name, room, contact } => {
            tx.execute(
                "INSERT INTO recipients (name, room, contact) VALUES (?1, ?2, ?3)",
                params![name, room, contact],
            )?;
            let id = tx.last_insert_rowid();
            audit(tx, t, "recipient", &id.to_string(), "", "created", cause)?;
            ids.push(id);
        }
        Change::AddParcel { id, recipient } => {
            let known: Option<i64> =
                tx.query_row("SELECT id FROM recipients WHERE id = ?1", [recipient], |r| r.get(0)).optional()?;
            if known.is_none() {
                return Err(Fail::Domain(StoreError::NotFound { entity: "recipient", id: recipient.to_string() }));
            }
            let n = tx.execute(
                "INSERT OR IGNORE INTO parcels (id, recipient, state, updated_s) VALUES (?1, ?2, 'received', ?3)",
                params![id, recipient, t],
            )?;
            if n == 0 {
                return Err(Fail::Domain(StoreError::Exists { entity: "parcel", id: id.clone() }));
            }
            audit(tx, t, "parcel", id, "", "received", cause)?;
        }
        Change::AddRobot { id, token_hash } => {
            let n = tx.execute(
                "INSERT OR IGNORE INTO robots (id, token_hash, state) VALUES (?1, ?2, 'offline')",
                params![id, token_hash],
            )?;
            if n == 0 {
                return Err(Fail::Domain(StoreError::Exists { entity: "robot", id: id.clone() }));
            }
            audit(tx, t, "robot", id, "", "offline", cause)?;
        }
        Change::Parcel { id, to, robot } => {
            let (from, tour) = parcel_state(id)?;
            if let Some(r) = robot {
                let owner: Option<String> = match tour {
                    Some(tid) => tx
                        .query_row("SELECT robot FROM tours WHERE id = ?1 AND state = 'open'", [tid], |x| x.get(0))
                        .optional()?,
                    None => None,
                };
                if owner.as_deref() != Some(r.as_str()) {
                    return Err(Fail::Domain(StoreError::NotYours { parcel: id.clone(), robot: r.clone() }));
                }
            }
            set(id, from, *to, tour)?;
        }
        Change::NewTour { robot, parcels } => {
            let known: Option<String> =
                tx.query_row("SELECT id FROM robots WHERE id = ?1", [robot], |r| r.get(0)).optional()?;
            if known.is_none() {
                return Err(Fail::Domain(StoreError::NotFound { entity: "robot", id: robot.clone() }));
            }
            tx.execute("INSERT INTO tours (robot, state) VALUES (?1, 'open')", [robot])?;
            let tid = tx.last_insert_rowid();
            audit(tx, t, "tour", &tid.to_string(), "", "open", cause)?;
            for (i, p) in parcels.iter().enumerate() {
                let (from, _) = parcel_state(p)?;
                set(p, from, ParcelState::Loaded, Some(tid))?;
                tx.execute(
                    "INSERT INTO tour_stops (tour, idx, parcel) VALUES (?1, ?2, ?3)",
                    params![tid, i as i64, p],
                )?;
            }
            ids.push(tid);
        }
        Change::CloseTour { id } => {
            let n = tx.execute("UPDATE tours SET state = 'done' WHERE id = ?1 AND state = 'open'", [id])?;
            if n == 0 {
                return Err(Fail::Domain(StoreError::NotFound { entity: "open tour", id: id.to_string() }));
            }
            audit(tx, t, "tour", &id.to_string(), "open", "done", cause)?;
        }
        Change::RobotStatus { id, state, floor, pose, battery } => {
            let old: Option<String> =
                tx.query_row("SELECT state FROM robots WHERE id = ?1", [id], |r| r.get(0)).optional()?;
            let Some(old) = old else {
                return Err(Fail::Domain(StoreError::NotFound { entity: "robot", id: id.clone() }));
            };
            tx.execute(
                "UPDATE robots SET state = ?2, floor = COALESCE(?3, floor), x = COALESCE(?4, x), y = COALESCE(?5, y),
                 yaw = COALESCE(?6, yaw), battery = COALESCE(?7, battery), seen_s = ?8 WHERE id = ?1",
                params![id, state, floor, pose.map(|p| p[0]), pose.map(|p| p[1]), pose.map(|p| p[2]), battery, t],
            )?;
            if &old != state {
                audit(tx, t, "robot", id, &old, state, cause)?;
            }
        }
        Change::Outbox { parcel, body } => {
            tx.execute(
                "INSERT INTO outbox (parcel, body, state, next_s) VALUES (?1, ?2, 'pending', ?3)",
                params![parcel, body, t],
            )?;
            let id = tx.last_insert_rowid();
            audit(tx, t, "outbox", &id.to_string(), "", "pending", cause)?;
            ids.push(id);
        }
        Change::OutboxResult { id, state, error, next_s } => {
            let old: Option<String> =
                tx.query_row("SELECT state FROM outbox WHERE id = ?1", [id], |r| r.get(0)).optional()?;
            let Some(old) = old else {
                return Err(Fail::Domain(StoreError::NotFound { entity: "outbox message", id: id.to_string() }));
            };
            tx.execute(
                "UPDATE outbox SET state = ?2, error = ?3, next_s = ?4, attempts = attempts + 1 WHERE id = ?1",
                params![id, state, error, next_s],
            )?;
            if state != "pending" {
                // Sent or given up: the link's token is kept only as its hash (links table).
                let body: String = tx.query_row("SELECT body FROM outbox WHERE id = ?1", [id], |r| r.get(0))?;
                tx.execute("UPDATE outbox SET body = ?2 WHERE id = ?1", params![id, redact_links(&body)])?;
            }
            if &old != state {
                audit(tx, t, "outbox", &id.to_string(), &old, state, cause)?;
            }
        }
        Change::AddLink { token_hash, parcel, expires_s } => {
            tx.execute(
                "INSERT INTO links (token_hash, parcel, expires_s) VALUES (?1, ?2, ?3)",
                params![token_hash, parcel, expires_s],
            )?;
        }
        Change::SetMeta { key, value } => {
            tx.execute("INSERT OR REPLACE INTO meta (key, value) VALUES (?1, ?2)", params![key, value])?;
            audit(tx, t, "meta", key, "", "set", cause)?;
        }
        Change::UseLink { token_hash } => {
            let row: Option<(String, f64, Option<f64>)> = tx
                .query_row("SELECT parcel, expires_s, used_s FROM links WHERE token_hash = ?1", [token_hash], |r| {
                    Ok((r.get(0)?, r.get(1)?, r.get(2)?))
                })
                .optional()?;
            match row {
                Some((parcel, exp, None)) if exp > t => {
                    tx.execute("UPDATE links SET used_s = ?2 WHERE token_hash = ?1", params![token_hash, t])?;
                    audit(tx, t, "link", &parcel, "unused", "used", cause)?;
                    *link_parcel = Some(parcel);
                }
                _ => return Err(Fail::Domain(StoreError::NotFound { entity: "usable link", id: "(token)".into() })),
            }
        }
    }
    Ok(())
}

impl Store for SqliteStore {
    fn apply(&mut self, seq: Option<(&str, u64)>, changes: &[Change], t_s: f64, cause: &str) -> StoreResult<Applied> {
        let path = self.path.clone();
        let e = |source| StoreError::Db { path: path.clone(), source };
        let tx = self.db.transaction().map_err(e)?;
        if let Some((robot, n)) = seq {
            let last: Option<i64> = tx
                .query_row("SELECT last_seq FROM robots WHERE id = ?1", [robot], |r| r.get(0))
                .optional()
                .map_err(e)?;
            let Some(last) = last else {
                return Err(StoreError::NotFound { entity: "robot", id: robot.into() });
            };
            // Compared as u64: a number past what the column holds is refused, never cast.
            let stored = i64::try_from(n).map_err(|_| StoreError::OutOfRange { field: "seq", value: n })?;
            if n <= u64::try_from(last).unwrap_or(0) {
                return Ok(Applied::Duplicate);
            }
            tx.execute("UPDATE robots SET last_seq = ?2 WHERE id = ?1", params![robot, stored]).map_err(e)?;
        }
        let (mut ids, mut link_parcel) = (Vec::new(), None);
        for c in changes {
            match apply_one(&tx, c, t_s, cause, &mut ids, &mut link_parcel) {
                Ok(()) => {}
                // Dropping `tx` rolls everything back.
                Err(Fail::Domain(d)) => return Err(d),
                Err(Fail::Db(x)) => return Err(e(x)),
            }
        }
        tx.commit().map_err(e)?;
        Ok(Applied::Done { ids, link_parcel })
    }

    fn recipients(&self) -> StoreResult<Vec<Recipient>> {
        let mut st = self.db.prepare("SELECT id, name, room, contact FROM recipients ORDER BY id").map_err(self.e())?;
        let rows =
            st.query_map([], |r| Ok(Recipient { id: r.get(0)?, name: r.get(1)?, room: r.get(2)?, contact: r.get(3)? }));
        rows.and_then(Iterator::collect).map_err(self.e())
    }

    fn parcels(&self) -> StoreResult<Vec<Parcel>> {
        let mut st = self
            .db
            .prepare("SELECT id, recipient, state, tour, updated_s FROM parcels ORDER BY id")
            .map_err(self.e())?;
        let rows = st.query_map([], parcel_row);
        rows.and_then(Iterator::collect).map_err(self.e())
    }

    fn parcel(&self, id: &str) -> StoreResult<Option<Parcel>> {
        self.db
            .query_row("SELECT id, recipient, state, tour, updated_s FROM parcels WHERE id = ?1", [id], parcel_row)
            .optional()
            .map_err(self.e())
    }

    fn robots(&self) -> StoreResult<Vec<RobotRecord>> {
        let mut st = self
            .db
            .prepare("SELECT id, state, floor, x, y, yaw, battery, seen_s FROM robots ORDER BY id")
            .map_err(self.e())?;
        let rows = st.query_map([], |r| {
            let (x, y, yaw): (Option<f64>, Option<f64>, Option<f64>) = (r.get(3)?, r.get(4)?, r.get(5)?);
            Ok(RobotRecord {
                id: r.get(0)?,
                state: r.get(1)?,
                floor: r.get(2)?,
                pose: match (x, y, yaw) {
                    (Some(x), Some(y), Some(w)) => Some([x, y, w]),
                    _ => None,
                },
                battery: r.get(6)?,
                seen_s: r.get(7)?,
            })
        });
        rows.and_then(Iterator::collect).map_err(self.e())
    }

    fn robot_token(&self, id: &str) -> StoreResult<Option<String>> {
        self.db
            .query_row("SELECT token_hash FROM robots WHERE id = ?1", [id], |r| r.get(0))
            .optional()
            .map_err(self.e())
    }

    fn last_seq(&self, robot: &str) -> StoreResult<u64> {
        let n: Option<i64> = self
            .db
            .query_row("SELECT last_seq FROM robots WHERE id = ?1", [robot], |r| r.get(0))
            .optional()
            .map_err(self.e())?;
        Ok(n.unwrap_or(0).max(0) as u64)
    }

    fn tours(&self) -> StoreResult<Vec<Tour>> {
        let mut st = self.db.prepare("SELECT id, robot, state FROM tours ORDER BY id").map_err(self.e())?;
        let heads: Vec<(i64, String, String)> = st
            .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
            .and_then(Iterator::collect)
            .map_err(self.e())?;
        let mut stops =
            self.db.prepare("SELECT parcel FROM tour_stops WHERE tour = ?1 ORDER BY idx").map_err(self.e())?;
        heads
            .into_iter()
            .map(|(id, robot, state)| {
                let parcels = stops.query_map([id], |r| r.get(0)).and_then(Iterator::collect).map_err(self.e())?;
                Ok(Tour { id, robot, state, parcels })
            })
            .collect()
    }

    fn audit(&self, after: i64) -> StoreResult<Vec<AuditEntry>> {
        self.rows(&format!("SELECT {AUDIT_COLS} FROM audit WHERE id > ?1 ORDER BY id"), [after], audit_row)
    }

    fn audit_tail(&self, n: usize) -> StoreResult<Vec<AuditEntry>> {
        self.rows(&format!("SELECT {AUDIT_COLS} FROM audit ORDER BY id DESC LIMIT ?1"), [n as i64], audit_row)
    }

    fn outbox(&self) -> StoreResult<Vec<OutboxEntry>> {
        self.rows(&format!("SELECT {OUTBOX_COLS} FROM outbox ORDER BY id"), [], outbox_row)
    }

    fn outbox_due(&self, now: f64) -> StoreResult<Vec<OutboxEntry>> {
        let q = format!("SELECT {OUTBOX_COLS} FROM outbox WHERE state = 'pending' AND next_s <= ?1 ORDER BY id");
        self.rows(&q, [now], outbox_row)
    }

    fn link(&self, token_hash: &str) -> StoreResult<Option<LinkInfo>> {
        self.db
            .query_row("SELECT parcel, expires_s, used_s FROM links WHERE token_hash = ?1", [token_hash], link_row)
            .optional()
            .map_err(self.e())
    }

    fn meta(&self, key: &str) -> StoreResult<Option<String>> {
        self.db.query_row("SELECT value FROM meta WHERE key = ?1", [key], |r| r.get(0)).optional().map_err(self.e())
    }

    fn links_of(&self, parcel: &str) -> StoreResult<Vec<LinkInfo>> {
        let mut st =
            self.db.prepare("SELECT parcel, expires_s, used_s FROM links WHERE parcel = ?1").map_err(self.e())?;
        let rows = st.query_map([parcel], link_row);
        rows.and_then(Iterator::collect).map_err(self.e())
    }
}

const AUDIT_COLS: &str = "id, t_s, entity, entity_id, from_state, to_state, cause";
const OUTBOX_COLS: &str = "id, parcel, body, state, attempts, next_s, error";

fn audit_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<AuditEntry> {
    Ok(AuditEntry {
        id: r.get(0)?,
        t_s: r.get(1)?,
        entity: r.get(2)?,
        entity_id: r.get(3)?,
        from: r.get(4)?,
        to: r.get(5)?,
        cause: r.get(6)?,
    })
}

/// `body` with every recipient link's token (`/r/<token>`) replaced by `/r/redacted`.
pub fn redact_links(body: &str) -> String {
    let mut out = String::with_capacity(body.len());
    let mut rest = body;
    while let Some(i) = rest.find("/r/") {
        out.push_str(&rest[..i + 3]);
        rest = &rest[i + 3..];
        let n = rest.find(|c: char| !c.is_ascii_alphanumeric()).unwrap_or(rest.len());
        if n > 0 {
            out.push_str("redacted");
        }
        rest = &rest[n..];
    }
    out.push_str(rest);
    out
}

fn outbox_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<OutboxEntry> {
    Ok(OutboxEntry {
        id: r.get(0)?,
        parcel: r.get(1)?,
        body: r.get(2)?,
        state: r.get(3)?,
        attempts: r.get(4)?,
        next_s: r.get(5)?,
        error: r.get(6)?,
    })
}

fn link_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<LinkInfo> {
    Ok(LinkInfo { parcel: r.get(0)?, expires_s: r.get(1)?, used_s: r.get(2)? })
}

fn parcel_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Parcel> {
    let s: String = r.get(2)?;
    Ok(Parcel {
        id: r.get(0)?,
        recipient: r.get(1)?,
        state: ParcelState::parse(&s).unwrap_or(ParcelState::Received),
        tour: r.get(3)?,
        updated_s: r.get(4)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> SqliteStore {
        let mut s = SqliteStore::memory().unwrap();
        let add = [
            Change::AddRecipient { name: "Kim".into(), room: "704".into(), contact: "+82 10 0000 0000".into() },
            Change::AddParcel { id: "P1".into(), recipient: 1 },
            Change::AddParcel { id: "P2".into(), recipient: 1 },
            Change::AddRobot { id: "r1".into(), token_hash: "h".into() },
        ];
        s.apply(None, &add, 1.0, "operator").unwrap();
        s
    }

    #[test]
    fn transitions_are_validated_audited_and_rolled_back_together() {
        let mut s = setup();
        let tour = s
            .apply(None, &[Change::NewTour { robot: "r1".into(), parcels: vec!["P1".into()] }], 2.0, "departure")
            .unwrap();
        assert_eq!(tour, Applied::Done { ids: vec![1], link_parcel: None });
        // P1 is loaded; a batch that moves P1 on and P2 illegally is rolled back whole.
        let bad = [
            Change::Parcel { id: "P1".into(), to: ParcelState::EnRoute, robot: None },
            Change::Parcel { id: "P2".into(), to: ParcelState::Delivered, robot: None },
        ];
        let e = s.apply(None, &bad, 3.0, "test").unwrap_err();
        assert!(matches!(e, StoreError::Transition { from: "received", to: "delivered", .. }), "{e}");
        assert_eq!(s.parcel("P1").unwrap().unwrap().state, ParcelState::Loaded);
        // A robot may act only on its own tour's parcels.
        s.apply(None, &[Change::AddRobot { id: "r2".into(), token_hash: "h2".into() }], 3.0, "operator").unwrap();
        let theirs = Change::Parcel { id: "P1".into(), to: ParcelState::EnRoute, robot: Some("r2".into()) };
        assert!(matches!(s.apply(Some(("r2", 1)), &[theirs], 4.0, "r2").unwrap_err(), StoreError::NotYours { .. }));
        let mine = Change::Parcel { id: "P1".into(), to: ParcelState::EnRoute, robot: Some("r1".into()) };
        assert!(matches!(
            s.apply(Some(("r1", 1)), std::slice::from_ref(&mine), 4.0, "r1 seq 1").unwrap(),
            Applied::Done { .. }
        ));
        // The same sequence number again: a duplicate, nothing written.
        assert_eq!(s.apply(Some(("r1", 1)), &[mine], 5.0, "r1 seq 1").unwrap(), Applied::Duplicate);
        let log = s.audit(0).unwrap();
        let p1: Vec<(&str, &str)> =
            log.iter().filter(|a| a.entity_id == "P1").map(|a| (a.from.as_str(), a.to.as_str())).collect();
        assert_eq!(p1, [("", "received"), ("received", "loaded"), ("loaded", "en_route")]);
    }

    #[test]
    fn links_are_single_use_and_expire() {
        let mut s = setup();
        s.apply(None, &[Change::AddLink { token_hash: "t".into(), parcel: "P1".into(), expires_s: 100.0 }], 1.0, "x")
            .unwrap();
        s.apply(None, &[Change::AddLink { token_hash: "old".into(), parcel: "P2".into(), expires_s: 5.0 }], 1.0, "x")
            .unwrap();
        let used = s.apply(None, &[Change::UseLink { token_hash: "t".into() }], 10.0, "recipient").unwrap();
        assert_eq!(used, Applied::Done { ids: vec![], link_parcel: Some("P1".into()) });
        assert!(s.apply(None, &[Change::UseLink { token_hash: "t".into() }], 11.0, "recipient").is_err());
        assert!(s.apply(None, &[Change::UseLink { token_hash: "old".into() }], 10.0, "recipient").is_err());
    }

    #[test]
    fn a_database_file_survives_reopening_with_its_schema_version() {
        let dir = std::env::temp_dir().join(format!("storey-center-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("c.sqlite");
        let _ = std::fs::remove_file(&path);
        {
            let mut s = SqliteStore::open(&path).unwrap();
            s.apply(
                None,
                &[Change::AddRecipient { name: "A".into(), room: "1".into(), contact: "x".into() }],
                1.0,
                "op",
            )
            .unwrap();
        }
        let s = SqliteStore::open(&path).unwrap();
        assert_eq!(s.recipients().unwrap().len(), 1);
        let v: i64 = s.db.pragma_query_value(None, "user_version", |r| r.get(0)).unwrap();
        assert_eq!(v, MIGRATIONS.len() as i64);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
