//! `storey center`: the control center server, and `storey center demo-robot`, a scripted
//! robot that runs a tour against it (no simulator).

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use futures_util::{SinkExt, StreamExt};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use storey_center::center::{AsGiven, Center, CenterOptions, TourPlanner};
use storey_center::link::{CenterMsg, RobotLink, RobotMsg};
use storey_center::server::{CenterServer, Notifier, PrintNotifier, Webhook};
use storey_center::store::SqliteStore;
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

/// Orders tours on the building's graph (storey-plan's `order`).
struct MapPlanner {
    planner: Planner,
    station: usize,
}

impl TourPlanner for MapPlanner {
    fn order(&self, rooms: &[String]) -> Vec<usize> {
        let stops: Option<Vec<usize>> = rooms.iter().map(|r| self.planner.find(r).ok()).collect();
        let Some(stops) = stops else { return (0..rooms.len()).collect() };
        match self.planner.order(self.station, &stops) {
            // `order` names graph nodes: map them back to the rooms' positions.
            Ok(t) => t.order.iter().filter_map(|n| stops.iter().position(|s| s == n)).collect(),
            Err(_) => (0..rooms.len()).collect(),
        }
    }

    fn has_room(&self, room: &str) -> bool {
        self.planner.find(room).is_ok()
    }
}

pub fn run(a: CenterArgs) -> Result<()> {
    if let Some(CenterCommand::DemoRobot(d)) = a.command {
        return demo_robot(d);
    }
    if !(a.absent_timeout.is_finite() && a.absent_timeout > 0.0) {
        bail!("--absent-timeout {}: must be a positive number of seconds", a.absent_timeout);
    }
    let planner: Box<dyn TourPlanner> = match &a.map {
        None => Box::new(AsGiven),
        Some(dir) => {
            let bundle = Bundle::load(dir)?;
            let planner = Planner::new(bundle.graph, &PlannerOptions::default())?;
            let station = planner.find(&a.station).with_context(|| format!("--station {}", a.station))?;
            Box::new(MapPlanner { planner, station })
        }
    };
    let store = SqliteStore::open(&a.db)?;
    let operator = match std::env::var("STOREY_OPERATOR_TOKEN") {
        Ok(t) if t.len() >= 16 => t,
        Ok(_) => bail!("STOREY_OPERATOR_TOKEN must be 16 characters or more"),
        Err(_) => storey_center::random_token().context("no OS randomness for the operator token")?,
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
        let server = CenterServer::start(center, &operator, notifier, a.listen)
            .await
            .with_context(|| format!("listening on {}", a.listen))?;
        let url = server.url();
        println!("control center at {url} (database {})", a.db.display());
        if std::env::var("STOREY_OPERATOR_TOKEN").is_err() {
            println!("operator token: {operator}");
        }
        println!("dashboard: {url}/dashboard?token=…");
        server.wait().await;
        Ok(())
    })
}

fn demo_robot(d: DemoRobotArgs) -> Result<()> {
    if !(d.drive.is_finite() && d.drive >= 0.0) {
        bail!("--drive {}: must be 0 or more seconds", d.drive);
    }
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async move {
        let ws_url = format!("ws{}/robot", d.url.trim_end_matches('/').strip_prefix("http").unwrap_or(&d.url));
        let mut link = RobotLink::new(&d.robot, &d.token);
        let (mut ws, _) =
            tokio_tungstenite::connect_async(&ws_url).await.with_context(|| format!("connecting to {ws_url}"))?;
        for f in link.connect() {
            ws.send(Message::Text(f.into())).await?;
        }
        let f = link.send(RobotMsg::Departure);
        ws.send(Message::Text(f.into())).await?;
        let mut stops = None;
        let mut pending_answer: Option<String> = None;
        let mut to_return: Vec<String> = Vec::new();
        let (mut x, mut delivered) = (0.0f64, 0usize);
        loop {
            let m = tokio::time::timeout(Duration::from_secs(600), ws.next()).await.context("the center went quiet")?;
            let Some(Ok(Message::Text(t))) = m else { bail!("the center closed the link") };
            match link.receive(&t) {
                Some(CenterMsg::Refused { status, message, .. }) => bail!("refused: {status} {message}"),
                Some(CenterMsg::Tour { stops: s, tour }) => {
                    println!(
                        "tour {tour}: {}",
                        s.iter().map(|s| format!("{} → {}", s.parcel, s.room)).collect::<Vec<_>>().join(", ")
                    );
                    stops = Some(std::collections::VecDeque::from(s));
                }
                Some(CenterMsg::OpenBox { parcel }) if pending_answer.as_deref() == Some(&parcel) => {
                    println!("{parcel}: box open, delivered");
                    pending_answer = None;
                    delivered += 1;
                    let f = link.send(RobotMsg::Delivered { parcel });
                    ws.send(Message::Text(f.into())).await?;
                }
                Some(CenterMsg::RecipientAbsent { parcel }) if pending_answer.as_deref() == Some(&parcel) => {
                    println!("{parcel}: recipient absent, taking it back");
                    pending_answer = None;
                    to_return.push(parcel);
                }
                _ => {}
            }
            if pending_answer.is_some() {
                continue;
            }
            let Some(queue) = stops.as_mut() else { continue };
            match queue.pop_front() {
                Some(stop) => {
                    // Drive there, reporting the position each second.
                    let steps = d.drive.ceil() as usize;
                    for _ in 0..steps {
                        tokio::time::sleep(Duration::from_secs_f64(d.drive / steps.max(1) as f64)).await;
                        x += 1.0;
                        let p = RobotMsg::Position {
                            floor: "1".into(),
                            x,
                            y: 2.0,
                            yaw: 0.0,
                            battery: Some(0.9),
                            state: "driving".into(),
                        };
                        ws.send(Message::Text(link.send(p).into())).await?;
                    }
                    println!("at {} with {}: waiting for the recipient", stop.room, stop.parcel);
                    pending_answer = Some(stop.parcel.clone());
                    ws.send(Message::Text(link.send(RobotMsg::Arrived { parcel: stop.parcel }).into())).await?;
                }
                None => {
                    for parcel in std::mem::take(&mut to_return) {
                        ws.send(Message::Text(link.send(RobotMsg::Returned { parcel }).into())).await?;
                    }
                    // Wait for the last acknowledgements, then stop.
                    let end = tokio::time::Instant::now() + Duration::from_secs(10);
                    while link.pending() > 0 && tokio::time::Instant::now() < end {
                        if let Ok(Some(Ok(Message::Text(t)))) =
                            tokio::time::timeout(Duration::from_secs(1), ws.next()).await
                        {
                            link.receive(&t);
                        }
                    }
                    println!("tour done: {delivered} delivered");
                    let _ = ws.close(None).await;
                    return Ok(());
                }
            }
        }
    })
}
