//! `storey center`: the control center server, and `storey center demo-robot`, a scripted
//! robot that runs a tour against it (no simulator).

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use futures_util::{SinkExt, StreamExt};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use storey::desk::{MapPlanner, floor_plans};
use storey_center::center::{AsGiven, Center, CenterOptions, TourPlanner, hash_token};
use storey_center::link::{CenterMsg, RobotLink, RobotMsg};
use storey_center::server::{CenterServer, FloorPlan, Notifier, PrintNotifier, Webhook};
use storey_center::store::{Change, SqliteStore, Store};
use storey_map::Bundle;
use storey_plan::{Planner, PlannerOptions};
use tokio_tungstenite::tungstenite::Message;

/// `storey center` arguments.
#[derive(Args, Debug)]
pub struct CenterArgs {
    #[command(subcommand)]
    command: Option<CenterCommand>,
    /// The database file (created and migrated when new).
    #[arg(long, default_value = "storey.sqlite")]
    db: PathBuf,
    /// The integrated navigation map: rooms are checked against it and tours ordered on it.
    #[arg(long)]
    map: Option<PathBuf>,
    /// The node tours start and end at (with --map).
    #[arg(long, default_value = "dock")]
    station: String,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: SocketAddr,
    /// Recipient notices are POSTed here as JSON (else printed on stdout).
    #[arg(long)]
    webhook: Option<String>,
    /// Base URL of recipient links (default: the listen address).
    #[arg(long)]
    public_url: Option<String>,
    /// Seconds a robot waits at a door before the recipient is absent.
    #[arg(long, default_value_t = 120.0)]
    absent_timeout: f64,
}

#[derive(Subcommand, Debug)]
enum CenterCommand {
    /// A scripted robot: departs, visits each stop of its tour, waits for the recipient,
    /// delivers or brings the parcel back.
    DemoRobot(DemoRobotArgs),
}

#[derive(Args, Debug)]
struct DemoRobotArgs {
    /// The center's base URL.
    #[arg(long)]
    url: String,
    /// Robot id.
    #[arg(long, default_value = "r1")]
    robot: String,
    /// Its token (`POST /api/robots` gives it).
    #[arg(long)]
    token: String,
    /// Seconds of driving between stops (position heartbeats each second).
    #[arg(long, default_value_t = 3.0)]
    drive: f64,
}

pub fn run(a: CenterArgs) -> Result<()> {
    if let Some(CenterCommand::DemoRobot(d)) = a.command {
        return demo_robot(d);
    }
    if !(a.absent_timeout.is_finite() && a.absent_timeout > 0.0) {
        bail!("--absent-timeout {}: must be a positive number of seconds", a.absent_timeout);
    }
    let (planner, plans): (Box<dyn TourPlanner>, Vec<FloorPlan>) = match &a.map {
        None => (Box::new(AsGiven), Vec::new()),
        Some(dir) => {
            let bundle = Bundle::load(dir)?;
            let plans = floor_plans(&bundle)?;
            let planner = Planner::new(bundle.graph, &PlannerOptions::default())?;
            let station = planner.find(&a.station).with_context(|| format!("--station {}", a.station))?;
            (Box::new(MapPlanner { planner, station }), plans)
        }
    };
    let mut store = SqliteStore::open(&a.db)?;
    // The operator token: STOREY_OPERATOR_TOKEN, else the one made at the first start (only
    // its hash is kept), else a new one, printed once.
    const KEY: &str = "operator_token_sha256";
    let (operator_hash, new_token) = match std::env::var("STOREY_OPERATOR_TOKEN") {
        Ok(t) if t.len() >= 16 => (hash_token(&t), None),
        Ok(_) => bail!("STOREY_OPERATOR_TOKEN must be 16 characters or more"),
        Err(_) => match store.meta(KEY)? {
            Some(h) => (h, None),
            None => {
                let t = storey_center::random_token().context("no OS randomness for the operator token")?;
                let set = Change::SetMeta { key: KEY.into(), value: hash_token(&t) };
                store.apply(None, &[set], 0.0, "first start")?;
                (hash_token(&t), Some(t))
            }
        },
    };
    let public_url = a.public_url.clone().unwrap_or_default();
    let options = CenterOptions { absent_timeout_s: a.absent_timeout, public_url, ..CenterOptions::default() };
    let center = Center::new(Box::new(store), options, planner)?;
    let notifier: Arc<dyn Notifier> = match a.webhook {
        Some(url) => Arc::new(Webhook { url }),
        None => Arc::new(PrintNotifier),
    };
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async move {
        let server = CenterServer::start(center, &operator_hash, notifier, plans, a.listen)
            .await
            .with_context(|| format!("listening on {}", a.listen))?;
        let url = server.url();
        outln!("control center at {url} (database {})", a.db.display());
        match &new_token {
            Some(t) => outln!("operator token: {t} (made now, shown once; STOREY_OPERATOR_TOKEN overrides)"),
            None if std::env::var("STOREY_OPERATOR_TOKEN").is_err() => {
                outln!("operator token: the one printed at the first start (STOREY_OPERATOR_TOKEN overrides)")
            }
            None => {}
        }
        outln!("dashboard: {url}/dashboard?token=…");
        server.wait().await;
        Ok(())
    })
}

/// The scripted robot's progress, kept across reconnections.
#[derive(Default)]
struct Script {
    tour: Option<i64>,
    stops: std::collections::VecDeque<storey_center::link::Stop>,
    at_door: Option<String>,
    to_return: Vec<String>,
    delivered: usize,
    x: f64,
    finished: bool,
}

type Socket = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// One connection's worth of the tour; `Ok(true)` when the tour is done, `Err` when the
/// connection broke (the caller reconnects).
async fn drive_tour(ws: &mut Socket, link: &mut RobotLink, st: &mut Script, d: &DemoRobotArgs) -> Result<bool> {
    let send = async |ws: &mut Socket, f: String| -> Result<()> { Ok(ws.send(Message::Text(f.into())).await?) };
    loop {
        // Read what has arrived (wait while nothing can be done without an answer).
        let idle = st.tour.is_none() || st.at_door.is_some() || st.finished;
        let wait = if idle { Duration::from_secs(30) } else { Duration::from_millis(1) };
        match tokio::time::timeout(wait, ws.next()).await {
            Ok(Some(Ok(Message::Text(t)))) => match link.receive(&t) {
                Some(CenterMsg::Refused { status, message, .. }) if status == 401 => {
                    bail!("refused: {status} {message}")
                }
                Some(CenterMsg::Refused { status, message, .. }) => eprintln!("refused: {status} {message}"),
                Some(CenterMsg::Tour { stops, tour }) if st.tour.is_none() => {
                    outln!(
                        "tour {tour}: {}",
                        stops.iter().map(|s| format!("{} → {}", s.parcel, s.room)).collect::<Vec<_>>().join(", ")
                    );
                    st.tour = Some(tour);
                    st.stops = stops.into();
                }
                Some(CenterMsg::OpenBox { parcel }) if st.at_door.as_deref() == Some(&parcel) => {
                    outln!("{parcel}: box open, delivered");
                    st.at_door = None;
                    st.delivered += 1;
                    send(ws, link.send(RobotMsg::Delivered { parcel })).await?;
                }
                Some(CenterMsg::RecipientAbsent { parcel }) if st.at_door.as_deref() == Some(&parcel) => {
                    outln!("{parcel}: recipient absent, taking it back");
                    st.at_door = None;
                    st.to_return.push(parcel);
                }
                _ => {}
            },
            Ok(Some(Ok(_))) => {}
            Ok(_) => bail!("the connection closed"),
            // Acknowledgements that do not come: reconnect and resend.
            Err(_) if st.finished => bail!("no acknowledgement within 30 s"),
            Err(_) => {}
        }
        if st.finished {
            if link.pending() == 0 {
                return Ok(true);
            }
            continue;
        }
        if st.tour.is_none() || st.at_door.is_some() {
            continue;
        }
        match st.stops.pop_front() {
            Some(stop) => {
                let steps = d.drive.ceil().max(1.0) as usize;
                for _ in 0..steps {
                    tokio::time::sleep(Duration::from_secs_f64(d.drive / steps as f64)).await;
                    st.x += 1.0;
                    let p = RobotMsg::Position {
                        floor: "1".into(),
                        x: st.x,
                        y: 2.0,
                        yaw: 0.0,
                        battery: Some(0.9),
                        state: "driving".into(),
                    };
                    send(ws, link.send(p)).await?;
                }
                outln!("at {} with {}: waiting for the recipient", stop.room, stop.parcel);
                st.at_door = Some(stop.parcel.clone());
                send(ws, link.send(RobotMsg::Arrived { parcel: stop.parcel })).await?;
            }
            None => {
                for parcel in std::mem::take(&mut st.to_return) {
                    send(ws, link.send(RobotMsg::Returned { parcel })).await?;
                }
                st.finished = true;
            }
        }
    }
}

fn demo_robot(d: DemoRobotArgs) -> Result<()> {
    if !(d.drive.is_finite() && d.drive >= 0.0) {
        bail!("--drive {}: must be 0 or more seconds", d.drive);
    }
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async move {
        let ws_url = format!("ws{}/robot", d.url.trim_end_matches('/').strip_prefix("http").unwrap_or(&d.url));
        let mut link = RobotLink::new(&d.robot, &d.token);
        link.send(RobotMsg::Departure);
        let mut st = Script::default();
        let mut failures = 0u32;
        loop {
            // Reconnect with backoff (0.1 s doubling to 2 s), at most 60 failures in a row.
            let mut ws = match tokio_tungstenite::connect_async(&ws_url).await {
                Ok((ws, _)) => ws,
                Err(e) => {
                    failures += 1;
                    if failures > 60 {
                        bail!("connecting to {ws_url}: {e}");
                    }
                    tokio::time::sleep(Duration::from_secs_f64((0.1 * 2f64.powi(failures as i32 - 1)).min(2.0))).await;
                    continue;
                }
            };
            failures = 0;
            let hello: Result<()> = async {
                for f in link.connect() {
                    ws.send(Message::Text(f.into())).await?;
                }
                Ok(())
            }
            .await;
            if hello.is_err() {
                continue;
            }
            match drive_tour(&mut ws, &mut link, &mut st, &d).await {
                Ok(true) => {
                    outln!("tour done: {} delivered", st.delivered);
                    let _ = ws.close(None).await;
                    return Ok(());
                }
                Ok(false) => {}
                Err(e) if e.to_string().starts_with("refused: 401") => return Err(e),
                Err(e) => eprintln!("link: {e}; reconnecting"),
            }
        }
    })
}
