//! `storey elevator serve|call`: the simulated elevator bank behind the KONE-style API, and
//! a client that rides it (what the robot does, without the robot).

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use std::io::Write;
use std::net::SocketAddr;
use std::time::Duration;
use storey_elevator::bridge::RemoteBank;
use storey_elevator::client::{ClientOptions, Event, Link};
use storey_elevator::ride::{RideOptions, ride};
use storey_elevator::server::{Server, ServerOptions};
use storey_elevator::{Bank, Site, SiteOptions, parse_fault};
use storey_sim::{BuildingSpec, Sim};

/// `storey elevator` subcommands.
#[derive(Subcommand, Debug)]
pub enum ElevatorCommand {
    /// Serves a simulated bank (the building's cars) over the elevator API until stopped.
    Serve(ServeArgs),
    /// Rides a car from one floor to another through the API and prints every change.
    Call(CallArgs),
}

/// `storey elevator serve` arguments.
#[derive(Args, Debug)]
pub struct ServeArgs {
    /// The building: B, A or a building spec file.
    #[arg(long, default_value = "B")]
    building: String,
    /// Address to listen on (port 0: any free port; the URL is printed).
    #[arg(long, default_value = "127.0.0.1:8081")]
    listen: SocketAddr,
    /// Bank seconds per real second.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// The building's people walk and ride the cars too (calls of their own, full cars).
    #[arg(long, conflicts_with = "remote_cars")]
    people: bool,
    /// The cars are a simulator's in another process, which connects to `/sim/bank` with
    /// these client credentials and drives them (`storey_elevator::bridge`); the bank's
    /// clock is then that simulator's and `--speed` does not apply. The building must be
    /// the simulator's (the layouts are compared when it connects).
    #[arg(long)]
    remote_cars: bool,
    /// The client id the token endpoint accepts.
    #[arg(long, default_value = "storey")]
    client_id: String,
    /// Its secret (default: generated and printed).
    #[arg(long)]
    client_secret: Option<String>,
    /// A fault to inject, `KIND[:LIFT[:SECONDS]][@T]` (repeatable): drop, no-reply, cancel,
    /// out-of-service:L, in-service:L, door-held:L:S, skip-floor:L, expire-token; T in bank seconds.
    #[arg(long = "fault", value_name = "SPEC")]
    faults: Vec<String>,
    /// Site ids and limits (TOML, the fields of `SiteOptions`: building, area_base, area_step,
    /// destination_actions, terminals, idle_timeout_s, max_socket_s, token_lifetime_s, …).
    #[arg(long, value_name = "FILE")]
    site: Option<std::path::PathBuf>,
}

/// `storey elevator call` arguments.
#[derive(Args, Debug)]
pub struct CallArgs {
    /// Base URL of the API (as `storey elevator serve` prints it).
    #[arg(long)]
    url: String,
    /// Floor to board at (the building's level name).
    #[arg(long)]
    from: String,
    /// Floor to ride to.
    #[arg(long)]
    to: String,
    /// Client id.
    #[arg(long, default_value = "storey")]
    client_id: String,
    /// Client secret (default: `STOREY_ELEVATOR_SECRET`).
    #[arg(long)]
    client_secret: Option<String>,
    /// The group (bank) to ride, by its `groupId` (`storey elevator serve` lists them).
    #[arg(long, default_value = "1")]
    group: String,
    /// Bank seconds the doors are held at each end.
    #[arg(long, default_value_t = 3.0)]
    hold: f64,
    /// Real seconds the ride may take.
    #[arg(long, default_value_t = 600.0)]
    timeout: f64,
    /// Print one JSON object: {session_id, served, reason, events: [{t_s, topic, state}]}.
    #[arg(long)]
    json: bool,
}

pub fn run(c: ElevatorCommand) -> Result<()> {
    match c {
        ElevatorCommand::Serve(a) => serve(a),
        ElevatorCommand::Call(a) => call(a),
    }
}

fn serve(a: ServeArgs) -> Result<()> {
    let mut spec = BuildingSpec::resolve(&a.building)?;
    if !a.people {
        spec.people.per_floor = 0;
    }
    let site: SiteOptions = match &a.site {
        None => SiteOptions::default(),
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("{}", p.display()))?
        }
    };
    // The bank is sampled at least every 0.1 bank seconds (events carry that resolution).
    let tick_s = (0.1 / a.speed).clamp(0.005, 0.05);
    let mut options =
        ServerOptions { site, speed: a.speed, tick_s, client_id: a.client_id.clone(), ..ServerOptions::default() };
    if let Some(s) = a.client_secret {
        options.client_secret = s;
    }
    let faults: Vec<_> =
        a.faults.iter().map(|f| parse_fault(f).map_err(|e| anyhow::anyhow!("--fault: {e}"))).collect::<Result<_>>()?;
    let sim = Sim::new(spec);
    let (floors, cars) = (sim.world.floors.len(), sim.world.cars.len());
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let how = if a.remote_cars {
        // The server's clock is the simulator's that drives the cars: no ticker advances it.
        options.manual_clock = true;
        "cars driven by a simulator over /sim/bank".to_string()
    } else {
        format!("{}x real time", a.speed)
    };
    let title = format!("elevator bank of {} ({cars} cars, {floors} floors)", a.building);
    rt.block_on(async move {
        if a.remote_cars {
            let bank = RemoteBank::new(Bank::layout(&sim));
            serve_bank(Server::start(bank, options, a.listen).await?, &faults, &title, &how).await
        } else {
            serve_bank(Server::start(sim, options, a.listen).await?, &faults, &title, &how).await
        }
    })
}

/// Schedules the faults, prints how to reach the server, and serves until stopped.
async fn serve_bank<B: Bank + Send + 'static>(
    server: Server<B>,
    faults: &[(f64, storey_elevator::Fault)],
    title: &str,
    how: &str,
) -> Result<()> {
    for (at, f) in faults {
        server.schedule(*at, f.clone()).map_err(|e| anyhow::anyhow!("--fault: {e}"))?;
    }
    let (id, secret) = server.credentials();
    let url = server.url();
    let b = server.with(|s| s.site().building_id.clone());
    let layout = server.with(|s| s.bank().layout());
    // Best effort: a closed stdout does not stop the bank.
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{title} at {url} ({how})");
    let _ = writeln!(out, "client id: {id}");
    let _ = writeln!(out, "client secret: {secret}");
    let bid = &b["building:".len()..];
    let _ = writeln!(
        out,
        "token: POST {url}/api/v2/oauth2/token (Basic auth, scope callgiving/group:{bid}:GROUP, one per group)"
    );
    let _ = writeln!(
        out,
        "socket: ws{}/stream-v2?accessToken=… (subprotocol koneapi), buildingId {b}, groupId GROUP",
        &url[4..]
    );
    for (g, group) in layout.groups.iter().enumerate() {
        let lifts: Vec<&str> =
            group.lifts.iter().filter_map(|&l| layout.lifts.get(l)).map(|l| l.name.as_str()).collect();
        let id = Site::group_id(g);
        let _ = writeln!(
            out,
            "group {id}: bank {} (cars {}), scope {}",
            group.name,
            lifts.join(", "),
            Site::call_scope(bid, &id)
        );
    }
    let (from, to) =
        (layout.floors.first().cloned().unwrap_or_default(), layout.floors.last().cloned().unwrap_or_default());
    let _ = writeln!(
        out,
        "ride: storey elevator call --url {url} --client-secret {secret} --from {from} --to {to} [--group GROUP]"
    );
    let _ = out.flush();
    drop(out);
    server.wait().await;
    Ok(())
}

fn call(a: CallArgs) -> Result<()> {
    let secret = match a.client_secret.or_else(|| std::env::var("STOREY_ELEVATOR_SECRET").ok()) {
        Some(s) => s,
        None => bail!("--client-secret (or STOREY_ELEVATOR_SECRET) is required: `storey elevator serve` prints it"),
    };
    if !(a.hold.is_finite() && (0.0..=10.0).contains(&a.hold)) {
        bail!("--hold {}: must be 0 to 10 s (the API's hard_time)", a.hold);
    }
    if !(a.timeout.is_finite() && a.timeout > 0.0) {
        bail!("--timeout {}: must be a positive number of seconds", a.timeout);
    }
    let link =
        Link::connect(ClientOptions { group: a.group.clone(), ..ClientOptions::new(&a.url, &a.client_id, &secret) })?;
    // The first event says whether the link came up (a refused token fails at once).
    match link.wait(Duration::from_secs(15)) {
        Some(Event::Connected { .. }) => {}
        Some(Event::Failed { reason }) => bail!("{}: {reason}", a.url),
        Some(Event::Disconnected { reason }) => bail!("{}: {reason}", a.url),
        Some(other) => bail!("{}: unexpected first event {other:?}", a.url),
        None => bail!("{}: no connection within 15 s", a.url),
    }
    let json = a.json;
    let report = ride(&link, &a.from, &a.to, &RideOptions { hold_s: a.hold, timeout_s: a.timeout }, |e| {
        if !json {
            outln!("{:>8.2} s  {:<26} {}", e.t_s, e.topic, e.state);
        }
    })?;
    link.close();
    if json {
        outln!("{}", serde_json::to_string(&report)?);
    } else if report.served {
        outln!("served: call {} from {} to {}", report.session_id, a.from, a.to);
    }
    if !report.served {
        bail!("call {} not served: {}", report.session_id, report.reason.unwrap_or_default());
    }
    Ok(())
}
