//! Optimal multi-floor routes (paper section IV.B.1, eq. 5-8, done by an optimal search
//! instead of DFS): moving along an edge costs its length over the speed limit and riding
//! an elevator between two of a bank's nodes costs `g_elevator = w_elevator · cost(n_i, n_j)`
//! (eq. 6), the cost being the expected time of waiting, doors, boarding and the ride
//! itself. The search is hierarchical (see [`Planner`]) and returns the same optimum as
//! Dijkstra over the dense graph of every floor at once.

use crate::error::{PlanError, Result};
use std::cmp::Ordering;
use std::collections::{BTreeMap, BinaryHeap};
use storey_map::{DenseGraph, FloorId, Graph, NodeKind, interpolate};

/// Elevator timing (eq. 6's `cost`), per bank.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ElevatorModel {
    /// Expected wait for a car after the call (s).
    pub expected_wait_s: f64,
    /// Doors opening and closing, at both ends together (s).
    pub doors_s: f64,
    /// Boarding and leaving the car (s).
    pub boarding_s: f64,
    /// Rated car speed (m/s).
    pub speed_mps: f64,
    /// Car acceleration (m/s²).
    pub accel_mps2: f64,
    /// `w_elevator` of eq. 6.
    pub weight: f64,
}

impl Default for ElevatorModel {
    /// Measured on the simulator (issue 22): the robot's real rides in building B with its
    /// people took 72 s more than the car's travel on average over 20 seeded rides (19 s in
    /// an empty building); boarding (2 s letting people out, about 6 s in) and backing out
    /// (about 6 s) take 14 s, the doors 8 s, the rest is the wait for a car that has room.
    fn default() -> Self {
        ElevatorModel {
            expected_wait_s: 50.0,
            doors_s: 8.0,
            boarding_s: 14.0,
            speed_mps: 1.5,
            accel_mps2: 0.8,
            weight: 1.0,
        }
    }
}

impl ElevatorModel {
    /// Expected time (s) to ride `height_m` (trapezoidal speed profile) including the fixed parts.
    pub fn time_s(&self, height_m: f64) -> f64 {
        let (v, a, h) = (self.speed_mps, self.accel_mps2, height_m.abs());
        let ride = if h >= v * v / a { h / v + v / a } else { 2.0 * (h / a).sqrt() };
        self.weight * (self.expected_wait_s + self.doors_s + self.boarding_s + ride) // eq. (6): w_elevator · cost(n_i, n_j)
    }
}

/// Planner settings (deserialisable: a robot's TOML names only what it changes).
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerOptions {
    /// Driving speed where an edge has no limit (m/s).
    pub speed_mps: f64,
    /// Spacing of the dense nodes (m).
    pub spacing_m: f64,
    /// Elevator timing for banks not listed in `banks`.
    pub elevator: ElevatorModel,
    /// Per-bank timing.
    pub banks: BTreeMap<String, ElevatorModel>,
}

impl Default for PlannerOptions {
    fn default() -> Self {
        PlannerOptions {
            speed_mps: 1.0,
            spacing_m: storey_map::DEFAULT_SPACING_M,
            elevator: ElevatorModel::default(),
            banks: BTreeMap::new(),
        }
    }
}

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

/// How a search reached a node.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Via {
    /// Not reached.
    None,
    /// A start of the search.
    Seed,
    /// Along `edge` from node `from` (in a backward search: travel goes from this node to `from`).
    Drive { from: u32, edge: u32 },
    /// By elevator (only `times_from` rides; its paths are never walked back).
    Ride,
}

/// Distances and how each node was reached.
struct Search {
    dist: Vec<f64>,
    via: Vec<Via>,
}

/// A step of a route on the base graph.
#[derive(Clone, Copy, Debug)]
enum Step {
    Drive { from: usize, to: usize, edge: usize },
    Ride { from: usize, to: usize },
}

#[derive(PartialEq)]
struct Item(f64, usize);
impl Eq for Item {}
impl PartialOrd for Item {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Item {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
    }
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

    /// The expected time of riding from portal `q` to every node of its car on another
    /// floor (nothing when the bank or the car is out of service).
    fn for_each_ride(&self, q: usize, mut f: impl FnMut(usize, f64)) {
        let b = self.portal_bank[q] as usize;
        if self.bank_closed[b] || self.portal_closed[q] {
            return;
        }
        let from = &self.graph.nodes[self.portals[q] as usize];
        let h0 = self.graph.floors[from.floor.0 as usize].elevation_m;
        for r in self.bank_portals[b].iter().map(|&r| r as usize) {
            if self.portal_closed[r] || self.portal_car[r] != self.portal_car[q] {
                continue;
            }
            let to = &self.graph.nodes[self.portals[r] as usize];
            if to.floor != from.floor {
                let h = self.graph.floors[to.floor.0 as usize].elevation_m - h0;
                f(self.portals[r] as usize, self.models[b].time_s(h));
            }
        }
    }

    /// Dijkstra on the base graph from `seeds` (node, time); backwards along the arcs when
    /// `backward`, with elevator rides when `ride`, stopping once `stop` is settled.
    fn search(&self, seeds: &[(usize, f64)], backward: bool, ride: bool, stop: Option<usize>) -> Search {
        let n = self.graph.nodes.len();
        let mut s = Search { dist: vec![f64::INFINITY; n], via: vec![Via::None; n] };
        let mut heap = BinaryHeap::new();
        for &(u, d) in seeds {
            if d < s.dist[u] {
                s.dist[u] = d;
                s.via[u] = Via::Seed;
                heap.push(Item(d, u));
            }
        }
        while let Some(Item(d, u)) = heap.pop() {
            if d > s.dist[u] {
                continue;
            }
            if Some(u) == stop {
                break;
            }
            let arcs = if backward { &self.inc[u] } else { &self.out[u] };
            for a in arcs {
                let (v, e) = (a.to as usize, a.edge as usize);
                let nd = d + self.edge_time[e];
                if !self.edge_closed[e] && nd < s.dist[v] {
                    s.dist[v] = nd;
                    s.via[v] = Via::Drive { from: u as u32, edge: a.edge };
                    heap.push(Item(nd, v));
                }
            }
            if ride && self.portal_of[u] != NONE {
                self.for_each_ride(self.portal_of[u] as usize, |v, t| {
                    if d + t < s.dist[v] {
                        s.dist[v] = d + t;
                        s.via[v] = Via::Ride;
                        heap.push(Item(d + t, v));
                    }
                });
            }
        }
        s
    }

    /// Driving times from portal `q` to the other portals it reaches.
    fn table(&self, q: usize) -> Vec<(u32, f64)> {
        let s = self.search(&[(self.portals[q] as usize, 0.0)], false, false, None);
        (0..self.portals.len())
            .filter(|&r| r != q && s.dist[self.portals[r] as usize].is_finite())
            .map(|r| (r as u32, s.dist[self.portals[r] as usize]))
            .collect()
    }

    /// Expected travel times (s) from base node `from` to every base node.
    pub fn times_from(&self, from: usize) -> Vec<f64> {
        if from >= self.graph.nodes.len() {
            return vec![f64::INFINITY; self.graph.nodes.len()];
        }
        self.search(&[(from, 0.0)], false, true, None).dist
    }

    /// The dense node nearest to `position` on `floor` (the robot's pose snapped onto the
    /// graph); an error when it is farther than `max_snap_m`.
    pub fn snap(&self, floor: FloorId, position: [f64; 2], max_snap_m: f64) -> Result<usize> {
        let best = self
            .floor_dense
            .get(floor.0 as usize)
            .into_iter()
            .flatten()
            .map(|&i| {
                let p = self.dense.nodes[i as usize].position;
                (i as usize, ((p[0] - position[0]).powi(2) + (p[1] - position[1]).powi(2)).sqrt())
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((i, d)) if d <= max_snap_m => Ok(i),
            Some((_, d)) => Err(PlanError::OffGraph { distance_m: d, max_m: max_snap_m }),
            None => Err(PlanError::OffGraph { distance_m: f64::INFINITY, max_m: max_snap_m }),
        }
    }

    /// The optimal route from a pose on a floor (snapped within `max_snap_m`) to a base node.
    pub fn route_from_pose(&self, floor: FloorId, position: [f64; 2], max_snap_m: f64, to: usize) -> Result<Route> {
        let from = self.snap(floor, position, max_snap_m)?;
        if to >= self.graph.nodes.len() {
            return Err(PlanError::UnknownNode(to.to_string()));
        }
        self.route_dense(from, to)
    }

    /// The optimal route between two poses, each snapped onto its floor's dense graph
    /// within `max_snap_m` (the goal may lie on any floor and between base nodes).
    pub fn route_between_poses(
        &self,
        from: (FloorId, [f64; 2]),
        to: (FloorId, [f64; 2]),
        max_snap_m: f64,
    ) -> Result<Route> {
        let a = self.snap(from.0, from.1, max_snap_m)?;
        let b = self.snap(to.0, to.1, max_snap_m)?;
        self.route_dense(a, b)
    }

    /// The optimal route between two base nodes (graph node indices).
    pub fn route(&self, from: usize, to: usize) -> Result<Route> {
        let n = self.graph.nodes.len();
        if from >= n || to >= n {
            return Err(PlanError::UnknownNode(from.max(to).to_string()));
        }
        self.route_dense(from, to)
    }

    /// Base nodes next to dense node `d` with the time between them and `d`: leaving it
    /// (`towards`: the ends it can drive to) or arriving (the ends it can be reached from).
    fn ends(&self, d: usize, towards: bool) -> Vec<(usize, f64)> {
        let node = &self.dense.nodes[d];
        match (node.base, node.on_edge) {
            (Some(b), _) => vec![(b, 0.0)],
            (None, Some((e, s))) if !self.edge_closed[e] => {
                let edge = &self.graph.edges[e];
                // Along the edge's direction: from `from` to `to`.
                let (ahead, behind) = ((edge.to, (1.0 - s) * self.edge_time[e]), (edge.from, s * self.edge_time[e]));
                let mut ends = vec![if towards { ahead } else { behind }];
                if edge.bidirectional {
                    ends.push(if towards { behind } else { ahead });
                }
                ends
            }
            _ => Vec::new(),
        }
    }

    /// Both dense nodes interpolated on one edge, the goal reachable along it: the time.
    fn along_one_edge(&self, from: usize, to: usize) -> Option<f64> {
        let (Some((e, s)), Some((f, u))) = (self.dense.nodes[from].on_edge, self.dense.nodes[to].on_edge) else {
            return None;
        };
        (e == f && !self.edge_closed[e] && (u >= s || self.graph.edges[e].bidirectional))
            .then(|| (u - s).abs() * self.edge_time[e])
    }

    fn route_dense(&self, from: usize, to: usize) -> Result<Route> {
        if from == to || self.dense.nodes[from].base.is_some_and(|b| self.dense.nodes[to].base == Some(b)) {
            return Ok(Route { legs: Vec::new(), length_m: 0.0, time_s: 0.0 });
        }
        let goal_ends = self.ends(to, false);
        let fwd = self.search(&self.ends(from, true), false, false, None);
        let bwd = self.search(&goal_ends, true, false, None);
        // Driving only: through the best end of the goal's edge (a drive path enters it there).
        let (meet, direct) = goal_ends
            .iter()
            .map(|&(g, _)| (g, fwd.dist[g] + bwd.dist[g]))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((usize::MAX, f64::INFINITY));
        // The overlay: portals 0..P and the goal P. `prev[x]` is the overlay node before x
        // (NONE: reached from the start by driving), `rode[x]` whether that was a ride.
        let p = self.portals.len();
        let (mut dist, mut prev, mut rode) = (vec![f64::INFINITY; p + 1], vec![NONE; p + 1], vec![false; p + 1]);
        let mut heap = BinaryHeap::new();
        for (q, &node) in self.portals.iter().enumerate() {
            if fwd.dist[node as usize].is_finite() {
                dist[q] = fwd.dist[node as usize];
                heap.push(Item(dist[q], q));
            }
        }
        dist[p] = direct;
        heap.push(Item(dist[p], p));
        while let Some(Item(d, q)) = heap.pop() {
            if d > dist[q] {
                continue;
            }
            if q == p {
                break;
            }
            let mut relax = |r: usize, nd: f64, ride: bool| {
                if nd < dist[r] {
                    dist[r] = nd;
                    prev[r] = q as u32;
                    rode[r] = ride;
                    heap.push(Item(nd, r));
                }
            };
            for &(r, t) in &self.tables[q] {
                relax(r as usize, d + t, false);
            }
            let at_goal = bwd.dist[self.portals[q] as usize];
            if at_goal.is_finite() {
                // eq. (5): f_{a,i} + g_elevator + f_{b,j}, minimised over the elevator
                // nodes i, j (here exactly, by Dijkstra over the overlay, not by DFS: eq. (7)).
                relax(p, d + at_goal, false);
            }
            self.for_each_ride(q, |v, t| relax(self.portal_of[v] as usize, d + t, true));
        }
        // Start and goal on one edge: straight along it, when that is the quickest.
        if let Some(t) = self.along_one_edge(from, to)
            && t <= dist[p]
        {
            let (e, s) = self.dense.nodes[from].on_edge.expect("on an edge");
            let u = self.dense.nodes[to].on_edge.expect("on an edge").1;
            let along = &self.edge_dense[e];
            let (i, j) = (self.index_on_edge(e, from), self.index_on_edge(e, to));
            let nodes: Vec<usize> = if j > i {
                along[i + 1..=j].iter().map(|&x| x as usize).collect()
            } else {
                along[j..i].iter().rev().map(|&x| x as usize).collect()
            };
            let mut b = LegBuilder { planner: self, legs: Vec::new(), cur: None, at: from, length_m: 0.0 };
            b.drive(nodes.into_iter(), (u - s).abs() * self.edge_length[e], t);
            b.legs.extend(b.cur.take());
            return Ok(Route { legs: b.legs, length_m: b.length_m, time_s: t });
        }
        if !dist[p].is_finite() {
            let id = |d: usize| {
                let n = &self.dense.nodes[d];
                n.base.or(n.on_edge.map(|(e, _)| self.graph.edges[e].from)).map_or(-1, |i| self.graph.nodes[i].id)
            };
            return Err(PlanError::NoRoute { from: id(from), to: id(to) });
        }
        let mut chain = vec![p];
        while prev[*chain.last().expect("non-empty")] != NONE {
            chain.push(prev[*chain.last().expect("non-empty")] as usize);
        }
        chain.reverse();
        let node_of = |q: usize| if q == p { meet } else { self.portals[q] as usize };
        // The backward search's tree, walked forwards from `u` to an end of the goal's edge.
        let towards_goal = |mut u: usize, steps: &mut Vec<Step>| {
            while let Via::Drive { from, edge } = bwd.via[u] {
                steps.push(Step::Drive { from: u, to: from as usize, edge: edge as usize });
                u = from as usize;
            }
            u
        };
        // Start to the first overlay node: the forward search's tree, walked back.
        let mut steps = Vec::new();
        let first = walk_back(&fwd, node_of(chain[0]), &mut steps);
        let mut last = node_of(chain[0]);
        if chain.len() == 1 {
            last = towards_goal(last, &mut steps);
        }
        for w in chain.windows(2) {
            let a = node_of(w[0]);
            if rode[w[1]] {
                steps.push(Step::Ride { from: a, to: node_of(w[1]) });
            } else if w[1] == p {
                last = towards_goal(a, &mut steps);
            } else {
                let b = node_of(w[1]);
                let s = self.search(&[(a, 0.0)], false, false, Some(b));
                walk_back(&s, b, &mut steps);
            }
        }
        Ok(self.legs(from, first, &steps, (last, to), dist[p]))
    }

    /// Position of interpolated dense node `d` in `edge_dense[e]`.
    fn index_on_edge(&self, e: usize, d: usize) -> usize {
        self.edge_dense[e].iter().position(|&x| x as usize == d).unwrap_or(0)
    }

    /// The dense nodes between base node `end` of dense node `d`'s edge and `d`, from
    /// `end` to `d` (excluding `end`, including `d`), or with `leaving` from `d` to `end`
    /// (excluding `d`, including `end`); with the share of the edge covered and the edge.
    /// Empty for a base node.
    fn partial(&self, d: usize, end: usize, leaving: bool) -> (Vec<usize>, f64, usize) {
        let Some((e, s)) = self.dense.nodes[d].on_edge else { return (Vec::new(), 0.0, usize::MAX) };
        let along = &self.edge_dense[e];
        let i = self.index_on_edge(e, d);
        let (mut nodes, frac): (Vec<usize>, f64) = if end == self.graph.edges[e].from {
            (along[..=i].iter().map(|&x| x as usize).collect(), s)
        } else {
            (along[i..].iter().rev().map(|&x| x as usize).collect(), 1.0 - s)
        };
        if leaving {
            nodes.pop();
            nodes.reverse();
            nodes.push(end);
        }
        (nodes, frac, e)
    }

    /// Turns base steps into legs with dense paths; the start (dense node `from`) first
    /// drives to base node `first`, and the last step ends at base node `goal.0`, from
    /// where the goal (dense node `goal.1`) is reached along its edge.
    fn legs(&self, from: usize, first: usize, steps: &[Step], goal: (usize, usize), total: f64) -> Route {
        let mut b = LegBuilder { planner: self, legs: Vec::new(), cur: None, at: from, length_m: 0.0 };
        let (nodes, frac, e) = self.partial(from, first, true);
        if !nodes.is_empty() {
            b.drive(nodes.into_iter(), frac * self.edge_length[e], frac * self.edge_time[e]);
        }
        for &step in steps {
            match step {
                Step::Drive { from, to, edge } => {
                    let along = &self.edge_dense[edge];
                    let nodes: Vec<usize> = if self.graph.edges[edge].from == from {
                        along.iter().map(|&x| x as usize).collect()
                    } else {
                        along.iter().rev().map(|&x| x as usize).collect()
                    };
                    b.drive(nodes.into_iter().chain([to]), self.edge_length[edge], self.edge_time[edge]);
                }
                Step::Ride { from, to } => {
                    b.legs.extend(b.cur.take());
                    let q = self.portal_of[from] as usize;
                    let bank = self.portal_bank[q] as usize;
                    let (fa, fb) = (self.graph.nodes[from].floor, self.graph.nodes[to].floor);
                    let h = self.graph.floors[fb.0 as usize].elevation_m - self.graph.floors[fa.0 as usize].elevation_m;
                    b.legs.push(Leg::Elevator {
                        bank: self.banks[bank].clone(),
                        from: fa,
                        to: fb,
                        entry: from,
                        exit: to,
                        time_s: self.models[bank].time_s(h),
                    });
                    b.at = to;
                }
            }
        }
        let (nodes, frac, e) = self.partial(goal.1, goal.0, false);
        if !nodes.is_empty() {
            b.drive(nodes.into_iter(), frac * self.edge_length[e], frac * self.edge_time[e]);
        }
        b.legs.extend(b.cur.take());
        Route { legs: b.legs, length_m: b.length_m, time_s: total }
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

/// Appends the drive steps of `s`'s tree from its seed to `node`; returns the seed.
fn walk_back(s: &Search, node: usize, steps: &mut Vec<Step>) -> usize {
    let start = steps.len();
    let mut u = node;
    while let Via::Drive { from, edge } = s.via[u] {
        steps.push(Step::Drive { from: from as usize, to: u, edge: edge as usize });
        u = from as usize;
    }
    steps[start..].reverse();
    u
}

/// Collects floor legs from dense nodes driven through.
struct LegBuilder<'a> {
    planner: &'a Planner,
    legs: Vec<Leg>,
    /// The floor leg being extended (always a `Leg::Floor`).
    cur: Option<Leg>,
    /// The dense node the robot is at.
    at: usize,
    length_m: f64,
}

impl LegBuilder<'_> {
    fn drive(&mut self, nodes: impl Iterator<Item = usize>, length_m: f64, time_s: f64) {
        let dense = &self.planner.dense.nodes;
        let at = &dense[self.at];
        let leg = self.cur.get_or_insert_with(|| Leg::Floor {
            floor: at.floor,
            path: vec![at.position],
            base_nodes: at.base.into_iter().collect(),
            length_m: 0.0,
            time_s: 0.0,
        });
        if let Leg::Floor { path, base_nodes, length_m: l, time_s: t, .. } = leg {
            for i in nodes {
                path.push(dense[i].position);
                base_nodes.extend(dense[i].base);
                self.at = i;
            }
            *l += length_m;
            *t += time_s;
        }
        self.length_m += length_m;
    }
}
