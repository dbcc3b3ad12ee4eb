//! Optimal multi-floor routes (paper section IV.B.1, eq. 5-8, done by Dijkstra instead of
//! DFS): the search runs over the dense graph of every floor at once, where moving along
//! an edge costs its length over the speed limit and riding an elevator between two of a
//! bank's nodes costs `g_elevator = w_elevator · cost(n_i, n_j)` (eq. 6), the cost being
//! the expected time of waiting, doors, boarding and the ride itself.

use crate::error::{PlanError, Result};
use std::cmp::Ordering;
use std::collections::{BTreeMap, BTreeSet, BinaryHeap};
use storey_map::{DenseGraph, FloorId, Graph, NodeKind, interpolate};

/// Elevator timing (eq. 6's `cost`), per bank.
#[derive(Clone, Copy, Debug, PartialEq)]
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
    fn default() -> Self {
        ElevatorModel {
            expected_wait_s: 30.0,
            doors_s: 8.0,
            boarding_s: 10.0,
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
        self.weight * (self.expected_wait_s + self.doors_s + self.boarding_s + ride)
    }
}

/// Planner settings.
#[derive(Clone, Debug, PartialEq)]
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

#[derive(Clone, Copy, Debug)]
struct Arc {
    to: usize,
    time: f64,
    length: f64,
    /// Index of the bank for elevator arcs.
    bank: Option<usize>,
    /// Base edge it belongs to (for closing edges).
    edge: Option<usize>,
}

/// A routable building: the dense graph with elevator arcs, built once.
#[derive(Clone, Debug)]
pub struct Planner {
    graph: Graph,
    dense: DenseGraph,
    arcs: Vec<Vec<Arc>>,
    banks: Vec<String>,
    closed_edges: BTreeSet<usize>,
    closed_banks: BTreeSet<String>,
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

impl Planner {
    /// Prepares `graph` for routing.
    pub fn new(graph: Graph, o: &PlannerOptions) -> Planner {
        let dense = interpolate(&graph, o.spacing_m);
        let mut arcs = vec![Vec::new(); dense.nodes.len()];
        for (&(a, b, len, two_way), &edge) in dense.links.iter().zip(&dense.link_edge) {
            let speed = graph.edges.get(edge).and_then(|e| e.speed_limit).unwrap_or(o.speed_mps).max(1e-3);
            let arc = |to| Arc { to, time: len / speed, length: len, bank: None, edge: Some(edge) };
            arcs[a].push(arc(b));
            if two_way {
                arcs[b].push(arc(a));
            }
        }
        let mut banks: Vec<String> = Vec::new();
        let mut by_bank: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
        for (i, n) in graph.nodes.iter().enumerate() {
            if let NodeKind::Elevator { bank } = &n.kind {
                by_bank.entry(bank.as_str()).or_default().push(i);
            }
        }
        for (bank, nodes) in by_bank {
            let model = o.banks.get(bank).copied().unwrap_or(o.elevator);
            let bi = banks.len();
            banks.push(bank.to_owned());
            for &a in &nodes {
                for &b in &nodes {
                    let (fa, fb) = (graph.nodes[a].floor, graph.nodes[b].floor);
                    if fa != fb {
                        let h = graph.floors[fb.0 as usize].elevation_m - graph.floors[fa.0 as usize].elevation_m;
                        arcs[a].push(Arc { to: b, time: model.time_s(h), length: 0.0, bank: Some(bi), edge: None });
                    }
                }
            }
        }
        Planner { graph, dense, arcs, banks, closed_edges: BTreeSet::new(), closed_banks: BTreeSet::new() }
    }

    /// The graph routed on.
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// Closes (or reopens) a base edge, e.g. a blocked corridor.
    pub fn set_edge_closed(&mut self, edge: usize, closed: bool) {
        if closed {
            self.closed_edges.insert(edge)
        } else {
            self.closed_edges.remove(&edge)
        };
    }

    /// Marks a bank out of service (or back in).
    pub fn set_bank_closed(&mut self, bank: &str, closed: bool) {
        if closed {
            self.closed_banks.insert(bank.to_owned())
        } else {
            self.closed_banks.remove(bank)
        };
    }

    fn usable(&self, a: &Arc) -> bool {
        a.edge.is_none_or(|e| !self.closed_edges.contains(&e))
            && a.bank.is_none_or(|b| !self.closed_banks.contains(&self.banks[b]))
    }

    /// Shortest times from `from` to every dense node, with predecessors.
    fn dijkstra(&self, from: usize, stop_at: Option<usize>) -> (Vec<f64>, Vec<usize>) {
        let n = self.dense.nodes.len();
        let (mut dist, mut prev) = (vec![f64::INFINITY; n], vec![usize::MAX; n]);
        let mut heap = BinaryHeap::new();
        dist[from] = 0.0;
        heap.push(Item(0.0, from));
        while let Some(Item(d, u)) = heap.pop() {
            if d > dist[u] {
                continue;
            }
            if Some(u) == stop_at {
                break;
            }
            for a in self.arcs[u].iter().filter(|a| self.usable(a)) {
                let nd = d + a.time;
                if nd < dist[a.to] {
                    dist[a.to] = nd;
                    prev[a.to] = u;
                    heap.push(Item(nd, a.to));
                }
            }
        }
        (dist, prev)
    }

    /// Expected travel times (s) from base node `from` to every base node.
    pub fn times_from(&self, from: usize) -> Vec<f64> {
        let (d, _) = self.dijkstra(from, None);
        d[..self.graph.nodes.len()].to_vec()
    }

    /// The dense node nearest to `position` on `floor` (the robot's pose snapped onto the
    /// graph); an error when it is farther than `max_snap_m`.
    pub fn snap(&self, floor: FloorId, position: [f64; 2], max_snap_m: f64) -> Result<usize> {
        let best = self
            .dense
            .nodes
            .iter()
            .enumerate()
            .filter(|(_, n)| n.floor == floor)
            .map(|(i, n)| (i, ((n.position[0] - position[0]).powi(2) + (n.position[1] - position[1]).powi(2)).sqrt()))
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
        self.route_dense(from, to)
    }

    /// The optimal route between two base nodes (graph node indices).
    pub fn route(&self, from: usize, to: usize) -> Result<Route> {
        if from >= self.graph.nodes.len() {
            return Err(PlanError::UnknownNode(from.to_string()));
        }
        self.route_dense(from, to)
    }

    fn route_dense(&self, from: usize, to: usize) -> Result<Route> {
        let n = self.graph.nodes.len();
        if from >= self.dense.nodes.len() || to >= n {
            return Err(PlanError::UnknownNode(from.max(to).to_string()));
        }
        let (dist, prev) = self.dijkstra(from, Some(to));
        if !dist[to].is_finite() {
            let id = |i: usize| self.graph.nodes.get(i).map_or(-1, |n| n.id);
            return Err(PlanError::NoRoute { from: id(from), to: id(to) });
        }
        let mut path = vec![to];
        while *path.last().expect("non-empty") != from {
            path.push(prev[*path.last().expect("non-empty")]);
        }
        path.reverse();
        Ok(self.legs(&path, dist[to]))
    }

    fn legs(&self, path: &[usize], total: f64) -> Route {
        let mut legs = Vec::new();
        let mut length_m = 0.0;
        // The floor leg being extended (always a `Leg::Floor`).
        let mut cur: Option<Leg> = None;
        for w in path.windows(2) {
            let (a, b) = (w[0], w[1]);
            let arc = self.arcs[a]
                .iter()
                .filter(|x| x.to == b && self.usable(x))
                .min_by(|x, y| x.time.total_cmp(&y.time))
                .copied();
            let Some(arc) = arc else { continue };
            if let Some(bi) = arc.bank {
                legs.extend(cur.take());
                legs.push(Leg::Elevator {
                    bank: self.banks[bi].clone(),
                    from: self.graph.nodes[a].floor,
                    to: self.graph.nodes[b].floor,
                    entry: a,
                    exit: b,
                    time_s: arc.time,
                });
                continue;
            }
            let (na, nb) = (&self.dense.nodes[a], &self.dense.nodes[b]);
            let leg = cur.get_or_insert_with(|| Leg::Floor {
                floor: na.floor,
                path: vec![na.position],
                base_nodes: na.base.into_iter().collect(),
                length_m: 0.0,
                time_s: 0.0,
            });
            if let Leg::Floor { path, base_nodes, length_m: l, time_s: t, .. } = leg {
                path.push(nb.position);
                base_nodes.extend(nb.base);
                *l += arc.length;
                *t += arc.time;
            }
            length_m += arc.length;
        }
        legs.extend(cur.take());
        Route { legs, length_m, time_s: total }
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
