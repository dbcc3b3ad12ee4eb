//! The searches on the base graph (Dijkstra, forwards and backwards, with or without
//! rides) and the route queries, over the portal overlay (see [`super::Planner`]).

use super::legs::LegBuilder;
use super::{NONE, Planner, Route};
use crate::error::{PlanError, Result};
use std::cmp::Ordering;
use std::collections::BinaryHeap;
use storey_map::FloorId;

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
pub(super) enum Step {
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

impl Planner {
    /// The expected time of riding from portal `q` to every node of its car on another
    /// floor (nothing when the bank or the car is out of service).
    pub(super) fn for_each_ride(&self, q: usize, mut f: impl FnMut(usize, f64)) {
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
    pub(super) fn table(&self, q: usize) -> Vec<(u32, f64)> {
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
