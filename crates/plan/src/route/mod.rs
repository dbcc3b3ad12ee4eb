//! Optimal multi-floor routes (paper section IV.B.1, eq. 5-8, done by an optimal search
//! instead of DFS): moving along an edge costs its length over the speed limit and riding
//! an elevator between two of a bank's nodes costs `g_elevator = w_elevator · cost(n_i, n_j)`
//! (eq. 6), the cost being the expected time of waiting, doors, boarding and the ride
//! itself. The search is hierarchical (see [`Planner`]) and returns the same optimum as
//! Dijkstra over the dense graph of every floor at once.
//!
//! The module's files: `cost` (the elevator time model and the planner's settings),
//! `search` (the searches and the route queries), `legs` (base steps turned into legs of
//! dense paths); this file holds the planner, its build and its closures.

mod cost;
mod legs;
mod search;

pub use cost::{ElevatorModel, PlannerOptions};

use crate::error::{PlanError, Result};
use std::collections::BTreeMap;
use storey_map::{DenseGraph, FloorId, Graph, NodeKind, interpolate};

/// One part of a route.
#[derive(Clone, Debug, PartialEq)]
pub enum Leg {
    /// Driving on one floor.
    Floor {
        /// The floor.
        floor: FloorId,
        /// Dense node positions in the floor's frame `M_k` (m).
        path: Vec<[f64; 2]>,
        /// Base nodes passed (graph node indices).
        base_nodes: Vec<usize>,
        /// Length (m).
        length_m: f64,
        /// Expected time (s).
        time_s: f64,
    },
    /// An elevator ride.
    Elevator {
        /// Bank.
        bank: String,
        /// Boarding floor.
        from: FloorId,
        /// Leaving floor.
        to: FloorId,
        /// Elevator node boarded at (graph node index).
        entry: usize,
        /// Elevator node left at.
        exit: usize,
        /// Expected time (s).
        time_s: f64,
    },
}

/// A planned route.
#[derive(Clone, Debug, PartialEq)]
pub struct Route {
    /// Legs in order.
    pub legs: Vec<Leg>,
    /// Driven length (m).
    pub length_m: f64,
    /// Expected time (s).
    pub time_s: f64,
}

/// No node / portal.
const NONE: u32 = u32::MAX;

/// One direction of a base edge.
#[derive(Clone, Copy, Debug)]
struct Drive {
    /// The node at the other end.
    to: u32,
    /// The edge (index into `Graph::edges`).
    edge: u32,
}

/// A routable building, prepared once.
///
/// Routes are optimal over the dense graph, but the search is hierarchical: a dense path
/// between base nodes only follows base edges, so the searches run on the base graph
/// (the dense nodes are filled in afterwards), and the building is cut at its elevator
/// nodes ("portals"). For every portal the driving times to the other portals it reaches
/// without an elevator (its floor, usually) are computed once. A query then searches the
/// start's floor forwards, the goal's floor backwards, and between them only the small
/// overlay of portals: table arcs on a floor and elevator arcs of a bank. Closing an edge
/// recomputes the tables of the portals that can reach it.
#[derive(Clone, Debug)]
pub struct Planner {
    graph: Graph,
    dense: DenseGraph,
    /// Interpolated dense nodes of each base edge, in order from its `from` node.
    edge_dense: Vec<Vec<u32>>,
    /// Dense nodes of each floor.
    floor_dense: Vec<Vec<u32>>,
    edge_length: Vec<f64>,
    edge_time: Vec<f64>,
    /// Drive arcs leaving / entering each base node.
    out: Vec<Vec<Drive>>,
    inc: Vec<Vec<Drive>>,
    banks: Vec<String>,
    models: Vec<ElevatorModel>,
    /// Elevator nodes; `portal_of[node]` is the index into `portals` or [`NONE`].
    portals: Vec<u32>,
    portal_of: Vec<u32>,
    portal_bank: Vec<u32>,
    /// Car of each portal (index into `cars`, the elevator nodes' `car`): a ride stays in
    /// one car.
    portal_car: Vec<u32>,
    cars: Vec<String>,
    portal_closed: Vec<bool>,
    bank_portals: Vec<Vec<u32>>,
    /// Component of each base node when driving only (edges taken both ways, closed or not).
    component: Vec<usize>,
    /// Per portal: the other portals reached by driving only, with the times.
    tables: Vec<Vec<(u32, f64)>>,
    edge_closed: Vec<bool>,
    bank_closed: Vec<bool>,
}
impl Planner {
    /// Prepares `graph` for routing. A graph whose edges or nodes name what it does not
    /// have, a speed limit that is not positive, or settings out of range are errors here
    /// (before, they panicked at the first route or turned into 1 mm/s or NaN costs).
    pub fn new(graph: Graph, o: &PlannerOptions) -> Result<Planner> {
        check(&graph, o)?;
        let dense = interpolate(&graph, o.spacing_m);
        let n = graph.nodes.len();
        let mut edge_dense = vec![Vec::new(); graph.edges.len()];
        for (i, d) in dense.nodes.iter().enumerate().skip(n) {
            if let Some((e, _)) = d.on_edge {
                edge_dense[e].push(i as u32);
            }
        }
        let mut floor_dense = vec![Vec::new(); graph.floors.len()];
        for (i, d) in dense.nodes.iter().enumerate() {
            if let Some(f) = floor_dense.get_mut(d.floor.0 as usize) {
                f.push(i as u32);
            }
        }
        let (mut out, mut inc) = (vec![Vec::new(); n], vec![Vec::new(); n]);
        let (mut edge_length, mut edge_time) = (Vec::new(), Vec::new());
        for (ei, e) in graph.edges.iter().enumerate() {
            let (a, b) = (graph.nodes[e.from].position, graph.nodes[e.to].position);
            let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            let speed = e.speed_limit.unwrap_or(o.speed_mps);
            edge_length.push(len);
            edge_time.push(len / speed); // eq. (8): the floor part f^{N_k} of the cost, summed along edges
            if e.from == e.to {
                continue;
            }
            let (f, t, edge) = (e.from as u32, e.to as u32, ei as u32);
            out[e.from].push(Drive { to: t, edge });
            inc[e.to].push(Drive { to: f, edge });
            if e.bidirectional {
                out[e.to].push(Drive { to: f, edge });
                inc[e.from].push(Drive { to: t, edge });
            }
        }
        let component = graph.component_ids(false);
        let mut by_bank: BTreeMap<&str, Vec<(u32, &str)>> = BTreeMap::new();
        for (i, node) in graph.nodes.iter().enumerate() {
            if let NodeKind::Elevator { bank, car } = &node.kind {
                by_bank.entry(bank.as_str()).or_default().push((i as u32, car.as_str()));
            }
        }
        let (mut banks, mut models, mut portals, mut portal_bank, mut bank_portals, mut portal_car) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut cars: Vec<String> = Vec::new();
        let mut portal_of = vec![NONE; n];
        for (bank, nodes) in by_bank {
            let bi = banks.len() as u32;
            banks.push(bank.to_owned());
            models.push(o.banks.get(bank).copied().unwrap_or(o.elevator));
            let mut members = Vec::new();
            for (node, car) in nodes {
                portal_of[node as usize] = portals.len() as u32;
                members.push(portals.len() as u32);
                portals.push(node);
                portal_bank.push(bi);
                let id = cars.iter().position(|c| c == car).unwrap_or_else(|| {
                    cars.push(car.to_owned());
                    cars.len() - 1
                });
                portal_car.push(id as u32);
            }
            bank_portals.push(members);
        }
        let mut p = Planner {
            edge_closed: vec![false; graph.edges.len()],
            bank_closed: vec![false; banks.len()],
            tables: vec![Vec::new(); portals.len()],
            portal_closed: vec![false; portals.len()],
            portal_car,
            cars,
            graph,
            dense,
            edge_dense,
            floor_dense,
            edge_length,
            edge_time,
            out,
            inc,
            banks,
            models,
            portals,
            portal_of,
            portal_bank,
            bank_portals,
            component,
        };
        for q in 0..p.portals.len() {
            p.tables[q] = p.table(q);
        }
        Ok(p)
    }

    /// The graph routed on.
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// The dense graph routes are expressed in.
    pub fn dense(&self) -> &DenseGraph {
        &self.dense
    }

    /// Every usable directed arc of the dense graph with its expected time (s): driving
    /// links and elevator rides between a bank's nodes. What a flat search would run on
    /// (the benchmark's baseline).
    pub fn dense_arcs(&self) -> Vec<(usize, usize, f64)> {
        let mut arcs = Vec::with_capacity(2 * self.dense.links.len());
        for (&(a, b, len, two_way), &e) in self.dense.links.iter().zip(&self.dense.link_edge) {
            if self.edge_closed[e] {
                continue;
            }
            let t = if self.edge_length[e] > 0.0 { self.edge_time[e] * len / self.edge_length[e] } else { 0.0 };
            arcs.push((a, b, t));
            if two_way {
                arcs.push((b, a, t));
            }
        }
        for (q, &a) in self.portals.iter().enumerate() {
            self.for_each_ride(q, |b, t| arcs.push((a as usize, b, t)));
        }
        arcs
    }

    /// Closes (or reopens) a base edge (index into `Graph::edges`), e.g. a blocked
    /// corridor; routes planned afterwards go around it.
    pub fn set_edge_closed(&mut self, edge: usize, closed: bool) -> Result<()> {
        let Some(e) = self.graph.edges.get(edge) else { return Err(PlanError::UnknownEdge(edge)) };
        if self.edge_closed[edge] == closed {
            return Ok(());
        }
        self.edge_closed[edge] = closed;
        let c = self.component[e.from];
        for q in 0..self.portals.len() {
            if self.component[self.portals[q] as usize] == c {
                self.tables[q] = self.table(q);
            }
        }
        Ok(())
    }

    /// Marks a bank out of service (or back in); an error naming it when the graph has no
    /// elevator node of that bank.
    pub fn set_bank_closed(&mut self, bank: &str, closed: bool) -> Result<()> {
        let b = self
            .banks
            .iter()
            .position(|x| x == bank)
            .ok_or_else(|| PlanError::UnknownNode(format!("{bank} (no elevator node of that bank)")))?;
        self.bank_closed[b] = closed;
        Ok(())
    }

    /// Marks one car out of service (or back in): every elevator node of car `car`.
    /// An error when no elevator node is of that car.
    pub fn set_car_closed(&mut self, car: &str, closed: bool) -> Result<usize> {
        let id = self.cars.iter().position(|c| c == car).map(|i| i as u32);
        let mut n = 0;
        for (q, c) in self.portal_car.iter().enumerate() {
            if Some(*c) == id {
                self.portal_closed[q] = closed;
                n += 1;
            }
        }
        if n == 0 {
            return Err(PlanError::UnknownNode(format!("{car} (no elevator node of that car)")));
        }
        Ok(n)
    }

    /// The base node a user means: `FLOOR:NODE_ID`, a room number, or a node name.
    pub fn find(&self, what: &str) -> Result<usize> {
        let g = &self.graph;
        if let Some((floor, id)) = what.split_once(':')
            && let (Some(f), Ok(id)) = (g.floor(floor), id.parse::<i64>())
        {
            return g
                .nodes
                .iter()
                .position(|n| n.floor == f && n.id == id)
                .ok_or_else(|| PlanError::UnknownNode(what.into()));
        }
        let room = g.nodes.iter().position(|n| matches!(&n.kind, NodeKind::Destination { room } if room == what));
        room.or_else(|| g.nodes.iter().position(|n| n.name.as_deref() == Some(what)))
            .or_else(|| (what == "dock").then(|| g.nodes.iter().position(|n| n.kind == NodeKind::Dock)).flatten())
            .ok_or_else(|| PlanError::UnknownNode(what.into()))
    }
}

/// The checks of [`Planner::new`].
fn check(g: &Graph, o: &PlannerOptions) -> Result<()> {
    let setting = |name: String, value: f64, expected: &'static str| {
        Err(PlanError::Setting { name, value: value.to_string(), expected })
    };
    for (name, v) in [("speed_mps", o.speed_mps), ("spacing_m", o.spacing_m)] {
        if !(v.is_finite() && v > 0.0) {
            return setting(name.into(), v, "a positive, finite number");
        }
    }
    for (bank, m) in std::iter::once(("elevator", &o.elevator)).chain(o.banks.iter().map(|(b, m)| (b.as_str(), m))) {
        for (field, v) in [("speed_mps", m.speed_mps), ("accel_mps2", m.accel_mps2)] {
            if !(v.is_finite() && v > 0.0) {
                return setting(format!("{bank}.{field}"), v, "a positive, finite number");
            }
        }
        let times = [("expected_wait_s", m.expected_wait_s), ("doors_s", m.doors_s), ("boarding_s", m.boarding_s)];
        for (field, v) in times.into_iter().chain([("weight", m.weight)]) {
            if !(v.is_finite() && v >= 0.0) {
                return setting(format!("{bank}.{field}"), v, "a finite number, 0 or more");
            }
        }
    }
    let bad = |m: String| Err(PlanError::InvalidGraph(m));
    for (i, n) in g.nodes.iter().enumerate() {
        if n.floor.0 as usize >= g.floors.len() {
            return bad(format!(
                "node {} (index {i}) is on floor {}; the graph has {}",
                n.id,
                n.floor.0,
                g.floors.len()
            ));
        }
        if !(n.position[0].is_finite() && n.position[1].is_finite()) {
            return bad(format!("node {} (index {i}) has position {:?}", n.id, n.position));
        }
    }
    for (i, e) in g.edges.iter().enumerate() {
        if e.from >= g.nodes.len() || e.to >= g.nodes.len() {
            return bad(format!("edge {i} joins nodes {} and {}; the graph has {}", e.from, e.to, g.nodes.len()));
        }
        if let Some(v) = e.speed_limit
            && !(v.is_finite() && v > 0.0)
        {
            return setting(format!("edge {i} speed_limit"), v, "a positive speed (m/s)");
        }
    }
    Ok(())
}
