//! `storey route …`: routes and delivery orders on a map bundle (an adapter over storey-plan).

use anyhow::Result;
use clap::{Args, Subcommand};
use serde_json::{Value, json};
use std::path::PathBuf;
use storey_map::Bundle;
use storey_plan::{Leg, Planner, PlannerOptions};

/// `storey route` arguments: a route, or `order`.
#[derive(Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct RouteArgs {
    #[command(subcommand)]
    order: Option<RouteCommand>,
    /// The map bundle folder.
    #[arg(long)]
    map: Option<PathBuf>,
    /// Start: `FLOOR:NODE_ID`, a room number, a node name, or a pose `FLOOR@X,Y` (m, in the
    /// floor's frame; snapped onto the graph).
    #[arg(long)]
    from: Option<String>,
    /// Goal: the same forms as `--from`.
    #[arg(long)]
    to: Option<String>,
    /// How far a pose may be from the graph (m).
    #[arg(long, default_value_t = 3.0)]
    snap: f64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// `storey route order`.
#[derive(Subcommand)]
pub enum RouteCommand {
    /// The order of visiting rooms from a start and back, minimising expected time.
    Order {
        /// The map bundle folder.
        #[arg(long)]
        map: PathBuf,
        /// Start and return: a node name (`dock`), room or `FLOOR:NODE_ID`.
        #[arg(long)]
        start: String,
        /// Rooms to visit, comma-separated.
        #[arg(long, value_delimiter = ',')]
        rooms: Vec<String>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

fn planner(map: &std::path::Path) -> Result<Planner> {
    Ok(Planner::new(Bundle::load(map)?.graph, &PlannerOptions::default())?)
}

/// Runs `storey route`.
pub fn run(a: RouteArgs) -> Result<()> {
    if let Some(RouteCommand::Order { map, start, rooms, json }) = a.order {
        if rooms.is_empty() {
            anyhow::bail!("route order needs --rooms (one or more, comma-separated)");
        }
        let p = planner(&map)?;
        let s = p.find(&start)?;
        let stops: Vec<usize> = rooms.iter().map(|r| p.find(r)).collect::<Result<_, _>>()?;
        let t = p.order(s, &stops)?;
        let names: Vec<String> = t.order.iter().map(|&i| room_of(&p, i)).collect();
        if json {
            outln!(
                "{}",
                json!({"order": names, "time_s": t.time_s, "descending_floor_time_s": t.descending_floor_time_s})
            );
        } else {
            outln!(
                "order {}  ({:.1} s; descending floors {:.1} s)",
                names.join(" -> "),
                t.time_s,
                t.descending_floor_time_s
            );
        }
        return Ok(());
    }
    let (Some(map), Some(from), Some(to)) = (a.map, a.from, a.to) else {
        anyhow::bail!("storey route needs --map, --from and --to (or the `order` subcommand)");
    };
    let p = planner(&map)?;
    let r = p.route_between_poses(place(&p, &from)?, place(&p, &to)?, a.snap)?;
    let g = p.graph();
    let floor = |f: storey_map::FloorId| g.floors[f.0 as usize].name.clone();
    let legs: Vec<Value> = r
        .legs
        .iter()
        .map(|l| match l {
            Leg::Floor { floor: f, path, base_nodes, length_m, time_s } => json!({
                "kind": "floor", "floor": floor(*f), "nodes": path, "base_nodes": base_nodes.iter().map(|&i| g.nodes[i].id).collect::<Vec<_>>(),
                "length_m": length_m, "time_s": time_s}),
            Leg::Elevator { bank, from, to, entry, exit, time_s } => json!({
                "kind": "elevator", "bank": bank, "from": floor(*from), "to": floor(*to),
                "entry": g.nodes[*entry].id, "exit": g.nodes[*exit].id, "nodes": [], "length_m": 0.0, "time_s": time_s}),
        })
        .collect();
    if a.json {
        outln!("{}", json!({"legs": legs, "length_m": r.length_m, "time_s": r.time_s}));
        return Ok(());
    }
    for l in &legs {
        match l["kind"].as_str() {
            Some("floor") => outln!(
                "drive on floor {:<4} {:>7.1} m {:>7.1} s",
                l["floor"].as_str().unwrap_or(""),
                l["length_m"].as_f64().unwrap_or(0.0),
                l["time_s"].as_f64().unwrap_or(0.0)
            ),
            _ => outln!(
                "elevator {} from {} to {} {:>7.1} s",
                l["bank"].as_str().unwrap_or(""),
                l["from"].as_str().unwrap_or(""),
                l["to"].as_str().unwrap_or(""),
                l["time_s"].as_f64().unwrap_or(0.0)
            ),
        }
    }
    outln!("total {:.1} m, {:.1} s", r.length_m, r.time_s);
    Ok(())
}

/// Where `what` is: a pose `FLOOR@X,Y`, or the node `Planner::find` names.
fn place(p: &Planner, what: &str) -> Result<(storey_map::FloorId, [f64; 2])> {
    let Some((floor, xy)) = what.split_once('@') else {
        let n = &p.graph().nodes[p.find(what)?];
        return Ok((n.floor, n.position));
    };
    let f = p.graph().floor(floor).ok_or_else(|| anyhow::anyhow!("{what}: the map has no floor `{floor}`"))?;
    let v = crate::args::numbers(xy, what, "a pose is FLOOR@X,Y (metres)", 2, 2)?;
    Ok((f, [v[0], v[1]]))
}

fn room_of(p: &Planner, i: usize) -> String {
    match &p.graph().nodes[i].kind {
        storey_map::NodeKind::Destination { room } => room.clone(),
        _ => p.graph().nodes[i].name.clone().unwrap_or_else(|| p.graph().nodes[i].id.to_string()),
    }
}
