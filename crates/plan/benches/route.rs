//! Route-query time (`cargo bench -p storey-plan`): synthetic buildings of 8 and 100 floors
//! (the latter ~1,000,000 dense nodes) with 4 elevator banks, and the simulator's built-in
//! 8-floor building B, each with seeded random cross-floor queries. Prints the median and
//! p90 per query of storey's hierarchical search and of petgraph's Dijkstra (with the goal
//! given, so it stops there) on the same dense graph and queries, and their ratio.
#![allow(missing_docs)]

use petgraph::graph::{DiGraph, NodeIndex};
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
                Some(b) => NodeKind::Elevator { bank: format!("bank{b}"), car: format!("bank{b}") },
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

fn median_p90(mut t: Vec<f64>) -> (f64, f64) {
    t.sort_by(f64::total_cmp);
    (t[t.len() / 2], t[(t.len() * 9 / 10).min(t.len() - 1)])
}

/// Times `queries` cross-floor queries with ours, the first `baseline` of them with petgraph.
fn measure(name: &str, g: Graph, queries: usize, baseline: usize) {
    let t0 = Instant::now();
    let planner = Planner::new(g, &PlannerOptions::default()).unwrap();
    let build_ms = t0.elapsed().as_secs_f64() * 1e3;
    let (n, dense) = (planner.graph().nodes.len(), planner.dense().nodes.len());
    let mut s = 7u64;
    let mut next = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 33) as usize % n
    };
    let pairs: Vec<(usize, usize)> = (0..queries)
        .map(|_| {
            let (a, mut b) = (next(), next());
            while planner.graph().nodes[b].floor == planner.graph().nodes[a].floor {
                b = next();
            }
            (a, b)
        })
        .collect();
    let mut ours = Vec::with_capacity(queries);
    let mut answers = Vec::with_capacity(queries);
    for &(a, b) in &pairs {
        let t = Instant::now();
        let r = std::hint::black_box(planner.route(a, b).expect("connected"));
        ours.push(t.elapsed().as_secs_f64() * 1e3);
        answers.push(r.time_s);
    }
    let mut pg = DiGraph::<(), f64>::with_capacity(dense, 0);
    for _ in 0..dense {
        pg.add_node(());
    }
    for (a, b, t) in planner.dense_arcs() {
        pg.add_edge(NodeIndex::new(a), NodeIndex::new(b), t);
    }
    let mut theirs = Vec::with_capacity(baseline);
    for (&(a, b), &want) in pairs.iter().zip(&answers).take(baseline) {
        let t = Instant::now();
        let d = std::hint::black_box(petgraph::algo::dijkstra(&pg, NodeIndex::new(a), Some(NodeIndex::new(b)), |e| {
            *e.weight()
        }));
        theirs.push(t.elapsed().as_secs_f64() * 1e3);
        let got = d.get(&NodeIndex::new(b)).copied().unwrap_or(f64::INFINITY);
        assert!((got - want).abs() < 1e-6, "petgraph {got} vs ours {want}");
    }
    let (om, o90) = median_p90(ours);
    let (pm, p90) = median_p90(theirs);
    println!(
        "{name}: {n} base / {dense} dense nodes, planner built in {build_ms:.0} ms\n  storey   {queries:>4} cross-floor queries: median {om:.4} ms, p90 {o90:.4} ms\n  petgraph {baseline:>4} of them (same answers): median {pm:.3} ms, p90 {p90:.3} ms\n  ours / petgraph median: {:.5}",
        om / pm
    );
}

fn main() {
    let b = storey_sim::BuildingSpec::builtin("B").expect("built-in building B");
    measure("building B (simulator, 8 floors)", storey_sim::building_graph(&storey_sim::World::new(b)), 1000, 1000);
    // 24 x 24 grid: 1104 edges of 5 m at 0.5 m spacing -> ~10.5k dense nodes per floor.
    measure("synthetic 8 floors", building(8, 24), 1000, 200);
    measure("synthetic 100 floors", building(100, 24), 1000, 20);
}
