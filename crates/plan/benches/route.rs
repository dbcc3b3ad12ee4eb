//! Route-query time on synthetic buildings (`cargo bench -p storey-plan`): a 100-floor
//! building of ~1,000,000 dense nodes with 4 elevator banks, and an 8-floor one, each with
//! seeded random cross-floor queries; prints the median and p90 per query. (The issue's
//! petgraph baseline and hierarchical search are not in yet.)
#![allow(missing_docs)]

use std::time::Instant;
use storey_map::{Edge, Floor, FloorId, Graph, Node, NodeKind};
use storey_plan::{Planner, PlannerOptions};

/// `floors` floors, each a `side` x `side` grid of corridors 5 m apart; banks at the four corners.
fn building(floors: u16, side: usize) -> Graph {
    let mut g = Graph {
        floors: (0..floors).map(|k| Floor { name: k.to_string(), elevation_m: k as f64 * 3.5 }).collect(),
        ..Graph::default()
    };
    let corners = [0, side - 1, side * (side - 1), side * side - 1];
    for f in 0..floors {
        let base = g.nodes.len();
        for i in 0..side * side {
            let kind = match corners.iter().position(|&c| c == i) {
                Some(b) => NodeKind::Elevator { bank: format!("bank{b}") },
                None => NodeKind::Ordinary,
            };
            g.nodes.push(Node {
                id: (f as i64) * 100_000 + i as i64,
                floor: FloorId(f),
                position: [(i % side) as f64 * 5.0, (i / side) as f64 * 5.0],
                kind,
                name: None,
            });
        }
        for r in 0..side {
            for c in 0..side {
                let i = base + r * side + c;
                if c + 1 < side {
                    g.edges.push(Edge { from: i, to: i + 1, bidirectional: true, speed_limit: None });
                }
                if r + 1 < side {
                    g.edges.push(Edge { from: i, to: i + side, bidirectional: true, speed_limit: None });
                }
            }
        }
    }
    for b in 0..4 {
        g.banks.insert(format!("bank{b}"), (0..floors).map(FloorId).collect());
    }
    g
}

fn measure(name: &str, g: Graph, queries: usize) {
    let t0 = Instant::now();
    let planner = Planner::new(g, &PlannerOptions::default());
    let build_ms = t0.elapsed().as_secs_f64() * 1e3;
    let n = planner.graph().nodes.len();
    let mut s = 7u64;
    let mut next = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 33) as usize % n
    };
    let mut times = Vec::with_capacity(queries);
    for _ in 0..queries {
        let (a, mut b) = (next(), next());
        while planner.graph().nodes[b].floor == planner.graph().nodes[a].floor {
            b = next();
        }
        let t = Instant::now();
        std::hint::black_box(planner.route(a, b).expect("connected"));
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "{name}: {n} base nodes, planner built in {build_ms:.0} ms; {queries} cross-floor queries: median {:.3} ms, p90 {:.3} ms",
        times[times.len() / 2],
        times[times.len() * 9 / 10]
    );
}

fn main() {
    // 24 x 24 grid: 1104 edges of 5 m at 0.5 m spacing -> ~10.5k dense nodes per floor.
    measure("8 floors", building(8, 24), 1000);
    measure("100 floors", building(100, 24), 40);
}
