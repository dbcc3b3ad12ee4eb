//! Routes on the real Open-RMF hotel and ROPOD maps, optimality against brute force, and
//! delivery orders on the tours of the seed paper's Table 2.

use proptest::prelude::*;
use storey_map::*;
use storey_plan::*;

fn floors_of(r: &Route) -> Vec<String> {
    r.legs
        .iter()
        .map(|l| match l {
            Leg::Floor { floor, .. } => format!("F{}", floor.0),
            Leg::Elevator { bank, from, to, .. } => format!("{bank}:{}->{}", from.0, to.0),
        })
        .collect()
}

#[test]
fn hotel_route_takes_the_faster_lift() {
    let Some(p) = storey_testdata::file("buildings/rmf", "hotel.building.yaml") else { return };
    let g = import_rmf_file(&p).unwrap();
    let mut planner = Planner::new(g, &PlannerOptions::default());
    let (from, to) = (planner.find("lobby").unwrap(), planner.find("L3_room15").unwrap());
    let r = planner.route(from, to).unwrap();
    let legs = floors_of(&r);
    assert_eq!(legs.len(), 3, "{legs:?}");
    assert!(legs[0] == "F0" && legs[2] == "F2" && legs[1].ends_with(":0->2"), "{legs:?}");
    // Floor legs stay on one floor and move at most the spacing per step.
    for l in &r.legs {
        if let Leg::Floor { path, .. } = l {
            assert!(
                path.windows(2)
                    .all(|w| ((w[0][0] - w[1][0]).powi(2) + (w[0][1] - w[1][1]).powi(2)).sqrt() <= 0.5 + 1e-9)
            );
        }
    }
    // The optimum is the better of the two lifts, each tried alone.
    let mut alone = Vec::new();
    for (closed, open) in [("Lift2", "Lift1"), ("Lift1", "Lift2")] {
        planner.set_bank_closed(closed, true);
        let only = planner.route(from, to).unwrap();
        assert!(floors_of(&only)[1].starts_with(open));
        alone.push(only.time_s);
        planner.set_bank_closed(closed, false);
    }
    let best = alone[0].min(alone[1]);
    assert!((r.time_s - best).abs() < 1e-9, "{} vs {alone:?}", r.time_s);
    eprintln!("hotel lobby -> L3_room15: {:.1} m, {:.1} s via {}", r.length_m, r.time_s, legs[1]);
    // Both lifts out of service: no route to another floor, a clear error.
    planner.set_bank_closed("Lift1", true);
    planner.set_bank_closed("Lift2", true);
    assert!(matches!(planner.route(from, to), Err(PlanError::NoRoute { .. })));
    assert!(matches!(planner.find("room 999"), Err(PlanError::UnknownNode(_))));
}

#[test]
fn ropod_route_between_levels_rides_the_elevator() {
    let Some(p) = storey_testdata::file("buildings/osm", "ropod_brsu.osm") else { return };
    let doc = read_osm(&std::fs::read_to_string(&p).unwrap(), "ropod").unwrap();
    let (g, _) = graph_from_osm(&doc, "ropod", None).unwrap();
    let comps = g.components();
    let lift =
        comps.iter().find(|c| c.iter().any(|&i| matches!(g.nodes[i].kind, NodeKind::Elevator { .. }))).unwrap().clone();
    let a = *lift
        .iter()
        .find(|&&i| g.nodes[i].floor == FloorId(0) && !matches!(g.nodes[i].kind, NodeKind::Elevator { .. }))
        .unwrap();
    let b = *lift
        .iter()
        .find(|&&i| g.nodes[i].floor == FloorId(1) && !matches!(g.nodes[i].kind, NodeKind::Elevator { .. }))
        .unwrap();
    let planner = Planner::new(g, &PlannerOptions::default());
    let legs = floors_of(&planner.route(a, b).unwrap());
    assert_eq!(legs.iter().filter(|l| l.contains("->")).count(), 1, "{legs:?}");
    assert!(legs.iter().any(|l| l.starts_with("BRSU_A_E1:0->1")), "{legs:?}");
}

/// A graph where depth-first search's first path (neighbours in order) is the long way.
#[test]
fn beats_dfs_first_path() {
    let node =
        |id, x: f64, y: f64| Node { id, floor: FloorId(0), position: [x, y], kind: NodeKind::Ordinary, name: None };
    let e = |a, b| Edge { from: a, to: b, bidirectional: true, speed_limit: None };
    // 0 -> 1 -> 2 -> 3 is a 30 m detour; 0 -> 3 is 10 m. DFS visiting neighbour 1 first takes the detour.
    let g = Graph {
        floors: vec![Floor { name: "1".into(), elevation_m: 0.0 }],
        nodes: vec![node(0, 0.0, 0.0), node(1, 0.0, 10.0), node(2, 10.0, 10.0), node(3, 10.0, 0.0)],
        edges: vec![e(0, 1), e(1, 2), e(2, 3), e(0, 3)],
        banks: Default::default(),
    };
    let mut planner = Planner::new(g, &PlannerOptions::default());
    let r = planner.route(0, 3).unwrap();
    assert!((r.length_m - 10.0).abs() < 1e-9, "{}", r.length_m);
    // The direct corridor blocked at run time: the route is recomputed around it.
    planner.set_edge_closed(3, true);
    let r = planner.route(0, 3).unwrap();
    assert!((r.length_m - 30.0).abs() < 1e-9, "{}", r.length_m);
    planner.set_edge_closed(3, false);
    // From a pose: snapped onto the dense graph (0.5 m spacing), or refused when too far.
    let r = planner.route_from_pose(FloorId(0), [5.1, 0.2], 1.0, 3).unwrap();
    assert!((r.length_m - 5.0).abs() < 1e-9, "{}", r.length_m);
    assert!(matches!(planner.route_from_pose(FloorId(0), [5.0, 5.0], 1.0, 3), Err(PlanError::OffGraph { .. })));
}

fn brute_force(n: usize, edges: &[(usize, usize, f64)], from: usize, to: usize) -> f64 {
    fn go(u: usize, to: usize, d: f64, seen: &mut Vec<bool>, edges: &[(usize, usize, f64)], best: &mut f64) {
        if u == to {
            *best = best.min(d);
            return;
        }
        for &(a, b, w) in edges {
            for (x, y) in [(a, b), (b, a)] {
                if x == u && !seen[y] {
                    seen[y] = true;
                    go(y, to, d + w, seen, edges, best);
                    seen[y] = false;
                }
            }
        }
    }
    let mut seen = vec![false; n];
    seen[from] = true;
    let mut best = f64::INFINITY;
    go(from, to, 0.0, &mut seen, edges, &mut best);
    best
}

proptest! {
    /// Against every simple path on small random floors.
    #[test]
    fn optimal_against_all_simple_paths(pts in proptest::collection::vec((0.0f64..20.0, 0.0f64..20.0), 3..8),
                                        picks in proptest::collection::vec((0usize..8, 0usize..8), 2..14)) {
        let n = pts.len();
        let nodes: Vec<Node> = pts.iter().enumerate().map(|(i, &(x, y))| Node { id: i as i64, floor: FloorId(0), position: [x, y], kind: NodeKind::Ordinary, name: None }).collect();
        let mut edges = Vec::new();
        let mut list = Vec::new();
        for (a, b) in picks {
            let (a, b) = (a % n, b % n);
            if a != b && !list.iter().any(|&(x, y, _)| (x, y) == (a, b) || (x, y) == (b, a)) {
                let w = ((pts[a].0 - pts[b].0).powi(2) + (pts[a].1 - pts[b].1).powi(2)).sqrt();
                list.push((a, b, w));
                edges.push(Edge { from: a, to: b, bidirectional: true, speed_limit: None });
            }
        }
        let g = Graph { floors: vec![Floor { name: "1".into(), elevation_m: 0.0 }], nodes, edges, banks: Default::default() };
        let planner = Planner::new(g, &PlannerOptions { speed_mps: 1.0, ..PlannerOptions::default() });
        let want = brute_force(n, &list, 0, n - 1);
        match planner.route(0, n - 1) {
            Ok(r) => prop_assert!((r.time_s - want).abs() < 1e-6, "{} vs {}", r.time_s, want),
            Err(_) => prop_assert!(want.is_infinite()),
        }
    }
}

/// The seed paper's building B by hand: floors 1-8 (3.5 m apart), one corridor per floor
/// with the elevator bank at x = 0 and rooms k01..k08 every 5 m; the dock on floor 8.
fn building_b() -> Graph {
    let mut g = Graph {
        floors: (1..=8).map(|k| Floor { name: k.to_string(), elevation_m: (k - 1) as f64 * 3.5 }).collect(),
        ..Graph::default()
    };
    for k in 0..8u16 {
        let base = g.nodes.len();
        g.nodes.push(Node {
            id: k as i64 * 100,
            floor: FloorId(k),
            position: [0.0, 0.0],
            kind: NodeKind::Elevator { bank: "B".into() },
            name: None,
        });
        for r in 1..=8 {
            let room = format!("{}{:02}", k + 1, r);
            g.nodes.push(Node {
                id: k as i64 * 100 + r,
                floor: FloorId(k),
                position: [5.0 * r as f64, 0.0],
                kind: NodeKind::Destination { room },
                name: None,
            });
            g.edges.push(Edge {
                from: g.nodes.len() - 2,
                to: g.nodes.len() - 1,
                bidirectional: true,
                speed_limit: None,
            });
        }
        if k == 7 {
            g.nodes.push(Node {
                id: 799,
                floor: FloorId(7),
                position: [0.0, -6.0],
                kind: NodeKind::Dock,
                name: Some("dock".into()),
            });
            g.edges.push(Edge { from: base, to: g.nodes.len() - 1, bidirectional: true, speed_limit: None });
        }
    }
    g.banks.insert("B".into(), (0..8).map(FloorId).collect());
    g
}

#[test]
fn table2_tours_never_cost_more_than_the_descending_sort() {
    let Some(csv) = storey_testdata::file("field-test", "table2.csv") else { return };
    let planner = Planner::new(building_b(), &PlannerOptions::default());
    assert!(validate(planner.graph()).errors.is_empty());
    let dock = planner.find("dock").unwrap();
    let (mut ours, mut paper) = (0.0, 0.0);
    for line in std::fs::read_to_string(csv).unwrap().lines().skip(1) {
        let cols: Vec<&str> = line.split(',').collect();
        for tour in cols[3].split_whitespace() {
            // "8-7-4-8": start and end at the 8th-floor dock; stops on the floors between,
            // room 05 of each (mid-corridor).
            let floors: Vec<&str> = tour.split('-').collect();
            let stops: Vec<usize> =
                floors[1..floors.len() - 1].iter().map(|f| planner.find(&format!("{f}05")).unwrap()).collect();
            let t = planner.order(dock, &stops).unwrap();
            assert!(
                t.time_s <= t.descending_floor_time_s + 1e-9,
                "{}: {} > {}",
                cols[0],
                t.time_s,
                t.descending_floor_time_s
            );
            ours += t.time_s;
            paper += t.descending_floor_time_s;
        }
    }
    eprintln!("Table 2 tours on building B: planned {ours:.0} s, descending-floor sort {paper:.0} s");
    assert!(ours <= paper);
}
