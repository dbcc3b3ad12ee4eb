//! The topological graph of base nodes (paper section IV.A.2): nodes with a floor, a
//! position in that floor's map frame `M_k` and a kind; edges between nodes of one floor;
//! elevator banks that join floors through their elevator nodes.

use std::collections::BTreeMap;

/// Index of a floor in the building's order (lowest first).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct FloorId(pub u16);

/// One floor (level).
#[derive(Clone, Debug, PartialEq)]
pub struct Floor {
    /// The building's own name for it ("B1", "1", "L2", "RF").
    pub name: String,
    /// Height of its floor above the building's datum (m).
    pub elevation_m: f64,
}

/// What a base node is (paper: end-point, intersection, elevator, destination; plus the
/// ordinary two-way node and the dock).
#[derive(Clone, Debug, PartialEq)]
pub enum NodeKind {
    /// A corridor end: one direction.
    EndPoint,
    /// Several branches meet.
    Intersection {
        /// Number of branches (should equal the node's degree).
        branches: usize,
    },
    /// A node with two directions.
    Ordinary,
    /// A point on an elevator: the car's stop on this floor. The car's hall (where a
    /// robot waits in front of its door) is the stop's nearest neighbour on the floor
    /// ([`Graph::hall_of`]).
    Elevator {
        /// The bank (or lift) it belongs to.
        bank: String,
        /// The car (lift) of the bank whose stop this is: the name the elevator API gives
        /// the lift (OSM `storey:car`). A ride stays in one car. A map that names no car
        /// gives the bank's id (the bank is one lift).
        car: String,
    },
    /// A delivery destination.
    Destination {
        /// Room number (`ref` in OSM), unique in the building.
        room: String,
    },
    /// The docking station.
    Dock,
}

/// A base node.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    /// Stable id (an OSM node id, an RMF `level:vertex` index turned into a number, ...).
    pub id: i64,
    /// Floor.
    pub floor: FloorId,
    /// Position `(x, y)` in the floor's map frame `M_k` (m).
    pub position: [f64; 2],
    /// Kind.
    pub kind: NodeKind,
    /// Name people use ("lobby", "L2_room1", a recipient-facing label).
    pub name: Option<String>,
}

/// An edge between two nodes of one floor.
#[derive(Clone, Debug, PartialEq)]
pub struct Edge {
    /// Index of the first node in [`Graph::nodes`].
    pub from: usize,
    /// Index of the second node.
    pub to: usize,
    /// Drivable both ways.
    pub bidirectional: bool,
    /// Speed limit along it (m/s), if any.
    pub speed_limit: Option<f64>,
}

/// The building's graph.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Graph {
    /// Floors, lowest first; [`FloorId`] indexes this.
    pub floors: Vec<Floor>,
    /// Base nodes.
    pub nodes: Vec<Node>,
    /// Edges.
    pub edges: Vec<Edge>,
    /// Elevator banks by name, with the floors each claims to serve.
    pub banks: BTreeMap<String, Vec<FloorId>>,
}

impl Graph {
    /// Edges touching each node (indices into `edges`).
    pub fn incidence(&self) -> Vec<Vec<usize>> {
        let mut inc = vec![Vec::new(); self.nodes.len()];
        for (i, e) in self.edges.iter().enumerate() {
            inc[e.from].push(i);
            if e.to != e.from {
                inc[e.to].push(i);
            }
        }
        inc
    }

    /// Positions of the elevator nodes on `floor` (its map frame).
    pub fn elevator_positions(&self, floor: FloorId) -> Vec<[f64; 2]> {
        self.nodes
            .iter()
            .filter(|n| n.floor == floor && matches!(n.kind, NodeKind::Elevator { .. }))
            .map(|n| n.position)
            .collect()
    }

    /// The stop of car `car` on `floor` (an elevator node's index).
    pub fn car_stop(&self, car: &str, floor: FloorId) -> Option<usize> {
        self.nodes
            .iter()
            .position(|n| n.floor == floor && matches!(&n.kind, NodeKind::Elevator { car: c, .. } if c == car))
    }

    /// The hall of elevator node `stop`: its nearest neighbour on the same floor that is not
    /// an elevator node (where a robot waits in front of the door). `None` for a node that
    /// is not an elevator's or has no such neighbour.
    pub fn hall_of(&self, stop: usize) -> Option<usize> {
        let s = self.nodes.get(stop)?;
        if !matches!(s.kind, NodeKind::Elevator { .. }) {
            return None;
        }
        let d = |i: usize| {
            let p = self.nodes[i].position;
            (p[0] - s.position[0]).hypot(p[1] - s.position[1])
        };
        self.edges
            .iter()
            .filter_map(|e| match (e.from == stop, e.to == stop) {
                (true, false) => Some(e.to),
                (false, true) => Some(e.from),
                _ => None,
            })
            .filter(|&i| self.nodes[i].floor == s.floor && !matches!(self.nodes[i].kind, NodeKind::Elevator { .. }))
            .min_by(|&a, &b| d(a).total_cmp(&d(b)))
    }

    /// Index of the floor named `name`.
    pub fn floor(&self, name: &str) -> Option<FloorId> {
        self.floors.iter().position(|f| f.name == name).map(|i| FloorId(i as u16))
    }

    /// Nodes of each connected component, where elevator nodes of one bank join floors.
    pub fn components(&self) -> Vec<Vec<usize>> {
        let mut groups: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for (i, c) in self.component_ids(true).into_iter().enumerate() {
            groups.entry(c).or_default().push(i);
        }
        groups.into_values().collect()
    }

    /// For every node, the smallest node index of its connected component (edges taken
    /// both ways); with `through_elevators`, elevator nodes of one bank join floors too.
    pub fn component_ids(&self, through_elevators: bool) -> Vec<usize> {
        let mut parent: Vec<usize> = (0..self.nodes.len()).collect();
        fn root(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        let union = |a: usize, b: usize, p: &mut Vec<usize>| {
            let (ra, rb) = (root(p, a), root(p, b));
            if ra != rb {
                p[ra.max(rb)] = ra.min(rb);
            }
        };
        for e in &self.edges {
            union(e.from, e.to, &mut parent);
        }
        if through_elevators {
            let mut first_of_bank: BTreeMap<&str, usize> = BTreeMap::new();
            for (i, n) in self.nodes.iter().enumerate() {
                if let NodeKind::Elevator { bank, .. } = &n.kind {
                    let f = *first_of_bank.entry(bank.as_str()).or_insert(i);
                    union(f, i, &mut parent);
                }
            }
        }
        (0..self.nodes.len()).map(|i| root(&mut parent, i)).collect()
    }
}
