//! The building's topological graph as a person would draw it over the floor plans (in
//! JOSM): nodes along the corridor centre lines at their ends (end-points), where they meet
//! (intersections with their branch counts) and in front of every door; a destination node
//! in front of each room, an elevator node inside each car on every floor it serves (of its
//! car, named `CAR@FLOOR` for people, with a hall node `CAR-hall@FLOOR` in front of the door) and the dock behind the station's
//! gate. Positions are in the building frame.

use crate::world::{World, project_on_segment};
use std::collections::BTreeMap;
use storey_map::{Edge, Floor, FloorId, Graph, Node, NodeKind};

/// How far in front of a door its destination or hall node stands (m).
pub const DOOR_STANDOFF_M: f64 = 0.6;

fn crossing(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> Option<(f64, f64)> {
    let r = [b[0] - a[0], b[1] - a[1]];
    let s = [d[0] - c[0], d[1] - c[1]];
    let den = r[0] * s[1] - r[1] * s[0];
    if den.abs() < 1e-12 {
        return None;
    }
    let ac = [c[0] - a[0], c[1] - a[1]];
    let t = (ac[0] * s[1] - ac[1] * s[0]) / den;
    let u = (ac[0] * r[1] - ac[1] * r[0]) / den;
    let tol = 1e-6;
    ((-tol..=1.0 + tol).contains(&t) && (-tol..=1.0 + tol).contains(&u))
        .then_some((t.clamp(0.0, 1.0), u.clamp(0.0, 1.0)))
}

struct Builder {
    g: Graph,
    floor_start: usize,
}

impl Builder {
    fn node(&mut self, floor: usize, p: [f64; 2], kind: NodeKind, name: Option<String>) -> usize {
        if kind == NodeKind::Ordinary
            && let Some(i) = (self.floor_start..self.g.nodes.len()).find(|&i| {
                let n = &self.g.nodes[i];
                (n.position[0] - p[0]).abs() < 0.05 && (n.position[1] - p[1]).abs() < 0.05
            })
        {
            return i;
        }
        let id = (floor as i64 + 1) * 100_000 + (self.g.nodes.len() - self.floor_start) as i64 + 1;
        self.g.nodes.push(Node { id, floor: FloorId(floor as u16), position: p, kind, name });
        self.g.nodes.len() - 1
    }

    fn edge(&mut self, a: usize, b: usize) {
        if a != b && !self.g.edges.iter().any(|e| (e.from == a && e.to == b) || (e.from == b && e.to == a)) {
            self.g.edges.push(Edge { from: a, to: b, bidirectional: true, speed_limit: None });
        }
    }
}

/// The graph of `world` in the building frame.
pub fn building_graph(world: &World) -> Graph {
    let spec = &world.spec;
    let mut b = Builder { g: Graph::default(), floor_start: 0 };
    b.g.floors = spec.floors.iter().map(|f| Floor { name: f.name.clone(), elevation_m: f.elevation_m }).collect();
    for bank in &world.banks {
        b.g.banks.insert(bank.name.clone(), bank.floors.iter().map(|&k| FloorId(k as u16)).collect());
    }
    for (k, fl) in world.floors.iter().enumerate() {
        b.floor_start = b.g.nodes.len();
        let segs: Vec<([f64; 2], [f64; 2])> =
            fl.corridors.iter().flat_map(|c| c.windows(2).map(|w| (w[0], w[1]))).collect();
        if segs.is_empty() {
            continue;
        }
        // Split parameters along every corridor segment.
        let mut splits: Vec<Vec<f64>> = vec![vec![0.0, 1.0]; segs.len()];
        for i in 0..segs.len() {
            for j in i + 1..segs.len() {
                if let Some((t, u)) = crossing(segs[i].0, segs[i].1, segs[j].0, segs[j].1) {
                    splits[i].push(t);
                    splits[j].push(u);
                }
            }
        }
        // Things hung off the corridors: (door point, node to attach, chain of extra nodes).
        struct Attach {
            front: [f64; 2],
            nodes: Vec<([f64; 2], NodeKind, Option<String>)>,
        }
        let mut attach = Vec::new();
        for r in &fl.rooms {
            let front = [r.door[0] + r.out[0] * DOOR_STANDOFF_M, r.door[1] + r.out[1] * DOOR_STANDOFF_M];
            attach.push(Attach {
                front,
                nodes: vec![(front, NodeKind::Destination { room: r.number.clone() }, Some(r.number.clone()))],
            });
        }
        for c in world.cars.iter().filter(|c| c.floors.contains(&k)) {
            let d = c.door(k);
            let front = [d.center[0] + d.out[0] * DOOR_STANDOFF_M, d.center[1] + d.out[1] * DOOR_STANDOFF_M];
            let centre = [0.5 * (c.rect[0] + c.rect[2]), 0.5 * (c.rect[1] + c.rect[3])];
            attach.push(Attach {
                front,
                nodes: vec![
                    (front, NodeKind::Ordinary, Some(format!("{}-hall@{}", c.name, fl.name))),
                    (
                        centre,
                        NodeKind::Elevator { bank: world.banks[c.bank].name.clone(), car: c.name.clone() },
                        Some(format!("{}@{}", c.name, fl.name)),
                    ),
                ],
            });
        }
        if let Some(d) = world.dock.as_ref().filter(|d| d.floor == k) {
            let front = [d.gate[0] + d.out[0] * DOOR_STANDOFF_M, d.gate[1] + d.out[1] * DOOR_STANDOFF_M];
            attach.push(Attach {
                front,
                nodes: vec![
                    (front, NodeKind::Ordinary, Some("dock-gate".into())),
                    ([d.pose[0], d.pose[1]], NodeKind::Dock, Some("dock".into())),
                ],
            });
        }
        let mut anchor = Vec::new();
        for a in &attach {
            let (si, t, _) = segs
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    let (t, _, d) = project_on_segment(a.front, s.0, s.1);
                    (i, t, d)
                })
                .min_by(|x, y| x.2.total_cmp(&y.2))
                .unwrap_or((0, 0.0, 0.0));
            splits[si].push(t);
            anchor.push((si, t));
        }
        let at = |s: &([f64; 2], [f64; 2]), t: f64| [s.0[0] + t * (s.1[0] - s.0[0]), s.0[1] + t * (s.1[1] - s.0[1])];
        for (i, s) in segs.iter().enumerate() {
            let mut ts = splits[i].clone();
            ts.sort_by(f64::total_cmp);
            ts.dedup_by(|x, y| (*x - *y).abs() < 1e-9);
            let ids: Vec<usize> = ts.iter().map(|&t| b.node(k, at(s, t), NodeKind::Ordinary, None)).collect();
            for w in ids.windows(2) {
                b.edge(w[0], w[1]);
            }
        }
        for (a, (si, t)) in attach.iter().zip(anchor) {
            let mut prev = b.node(k, at(&segs[si], t), NodeKind::Ordinary, None);
            for (p, kind, name) in &a.nodes {
                let n = if *kind == NodeKind::Ordinary && name.is_none() {
                    b.node(k, *p, kind.clone(), None)
                } else {
                    let same = (b.g.nodes[prev].position[0] - p[0]).abs() < 0.05
                        && (b.g.nodes[prev].position[1] - p[1]).abs() < 0.05;
                    if same && b.g.nodes[prev].kind == NodeKind::Ordinary && b.g.nodes[prev].name.is_none() {
                        // The node lies on the corridor line itself: it becomes that node.
                        b.g.nodes[prev].kind = kind.clone();
                        b.g.nodes[prev].name = name.clone();
                        continue;
                    }
                    let id = (k as i64 + 1) * 100_000 + (b.g.nodes.len() - b.floor_start) as i64 + 1;
                    b.g.nodes.push(Node {
                        id,
                        floor: FloorId(k as u16),
                        position: *p,
                        kind: kind.clone(),
                        name: name.clone(),
                    });
                    b.g.nodes.len() - 1
                };
                b.edge(prev, n);
                prev = n;
            }
        }
    }
    // End-points and intersections from the degrees of plain corridor nodes.
    let mut degree: BTreeMap<usize, usize> = BTreeMap::new();
    for e in &b.g.edges {
        *degree.entry(e.from).or_default() += 1;
        *degree.entry(e.to).or_default() += 1;
    }
    for (i, n) in b.g.nodes.iter_mut().enumerate() {
        if n.kind == NodeKind::Ordinary {
            let d = degree.get(&i).copied().unwrap_or(0);
            n.kind = match d {
                0 | 1 => NodeKind::EndPoint,
                2 => NodeKind::Ordinary,
                d => NodeKind::Intersection { branches: d },
            };
        }
    }
    b.g
}
