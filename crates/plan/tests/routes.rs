//! Routes on the real Open-RMF hotel and ROPOD maps, optimality against brute force, and
//! delivery orders on the tours of the seed paper's Table 2 (on the simulator's building B).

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
    let mut planner = Planner::new(g, &PlannerOptions::default()).unwrap();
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
        planner.set_bank_closed(closed, true).unwrap();
        let only = planner.route(from, to).unwrap();
        assert!(floors_of(&only)[1].starts_with(open));
        alone.push(only.time_s);
        planner.set_bank_closed(closed, false).unwrap();
    }
    let best = alone[0].min(alone[1]);
    assert!((r.time_s - best).abs() < 1e-9, "{} vs {alone:?}", r.time_s);
    eprintln!("hotel lobby -> L3_room15: {:.1} m, {:.1} s via {}", r.length_m, r.time_s, legs[1]);
    // Both lifts out of service: no route to another floor, a clear error.
    planner.set_bank_closed("Lift1", true).unwrap();
    planner.set_bank_closed("Lift2", true).unwrap();
    assert!(matches!(planner.set_bank_closed("Lift 1", true), Err(PlanError::UnknownNode(_))));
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
    let planner = Planner::new(g, &PlannerOptions::default()).unwrap();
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
    let mut planner = Planner::new(g, &PlannerOptions::default()).unwrap();
    let r = planner.route(0, 3).unwrap();
    assert!((r.length_m - 10.0).abs() < 1e-9, "{}", r.length_m);
    // The direct corridor blocked at run time: the route is recomputed around it.
    planner.set_edge_closed(3, true).unwrap();
    let r = planner.route(0, 3).unwrap();
    assert!((r.length_m - 30.0).abs() < 1e-9, "{}", r.length_m);
    planner.set_edge_closed(3, false).unwrap();
    assert!(matches!(planner.set_edge_closed(99, true), Err(PlanError::UnknownEdge(99))));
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
        let planner = Planner::new(g, &PlannerOptions { speed_mps: 1.0, ..PlannerOptions::default() }).unwrap();
        let want = brute_force(n, &list, 0, n - 1);
        match planner.route(0, n - 1) {
            Ok(r) => prop_assert!((r.time_s - want).abs() < 1e-6, "{} vs {}", r.time_s, want),
            Err(_) => prop_assert!(want.is_infinite()),
        }
    }
}

/// Plain Dijkstra over every dense arc (the flat search the hierarchical one must equal).
fn flat_time(planner: &Planner, from: usize, to: usize) -> f64 {
    let n = planner.dense().nodes.len();
    let mut adj = vec![Vec::new(); n];
    for (a, b, t) in planner.dense_arcs() {
        adj[a].push((b, t));
    }
    let mut dist = vec![f64::INFINITY; n];
    let mut done = vec![false; n];
    dist[from] = 0.0;
    while let Some(u) = (0..n).filter(|&i| !done[i] && dist[i].is_finite()).min_by(|&a, &b| dist[a].total_cmp(&dist[b]))
    {
        done[u] = true;
        for &(v, t) in &adj[u] {
            dist[v] = dist[v].min(dist[u] + t);
        }
    }
    dist[to]
}

/// A route's own bookkeeping: leg times add up, floor legs move at most the spacing per
/// step and stay on their floor's nodes, rides join nodes of one bank on two floors.
fn check_route(planner: &Planner, r: &Route) -> std::result::Result<(), TestCaseError> {
    let g = planner.graph();
    let (mut time, mut length) = (0.0, 0.0);
    for l in &r.legs {
        match l {
            Leg::Floor { path, length_m, time_s, .. } => {
                let steps: f64 =
                    path.windows(2).map(|w| ((w[0][0] - w[1][0]).powi(2) + (w[0][1] - w[1][1]).powi(2)).sqrt()).sum();
                prop_assert!((steps - length_m).abs() < 1e-6, "path {steps} vs leg {length_m}");
                prop_assert!(
                    path.windows(2)
                        .all(|w| ((w[0][0] - w[1][0]).powi(2) + (w[0][1] - w[1][1]).powi(2)).sqrt() <= 0.5 + 1e-9)
                );
                time += time_s;
                length += length_m;
            }
            Leg::Elevator { bank, from, to, entry, exit, time_s } => {
                prop_assert!(from != to);
                prop_assert_eq!(g.nodes[*entry].floor, *from);
                prop_assert_eq!(g.nodes[*exit].floor, *to);
                for i in [entry, exit] {
                    let same_bank = matches!(&g.nodes[*i].kind, NodeKind::Elevator { bank: b, .. } if b == bank);
                    prop_assert!(same_bank, "node {} is not of bank {}", i, bank);
                }
                time += time_s;
            }
        }
    }
    prop_assert!((time - r.time_s).abs() < 1e-6, "legs {time} vs route {}", r.time_s);
    prop_assert!((length - r.length_m).abs() < 1e-6);
    Ok(())
}

/// A random building: `floors` floors of random nodes and edges (some one-way), two banks
/// with nodes on random floors, now and then a ramp between floors.
fn random_building(
    floors: u16,
    pts: &[(f64, f64, u16)],
    picks: &[(usize, usize, bool)],
    lifts: &[(usize, u8)],
) -> Graph {
    let n = pts.len();
    let mut g = Graph {
        floors: (0..floors).map(|k| Floor { name: k.to_string(), elevation_m: k as f64 * 3.0 }).collect(),
        ..Graph::default()
    };
    for (i, &(x, y, f)) in pts.iter().enumerate() {
        g.nodes.push(Node {
            id: i as i64,
            floor: FloorId(f % floors),
            position: [x, y],
            kind: NodeKind::Ordinary,
            name: None,
        });
    }
    for &(i, bank) in lifts {
        g.nodes[i % n].kind =
            NodeKind::Elevator { bank: format!("bank{}", bank % 2), car: format!("bank{}", bank % 2) };
    }
    for &(a, b, one_way) in picks {
        let (a, b) = (a % n, b % n);
        // Mostly edges on one floor; a few ramps across floors.
        let ramp = g.nodes[a].floor != g.nodes[b].floor;
        if a != b && (!ramp || (a + b) % 7 == 0) {
            g.edges.push(Edge {
                from: a,
                to: b,
                bidirectional: !one_way,
                speed_limit: if a % 3 == 0 { Some(0.5) } else { None },
            });
        }
    }
    for b in 0..2 {
        g.banks.insert(format!("bank{b}"), (0..floors).map(FloorId).collect());
    }
    g
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]
    /// The hierarchical search equals a flat Dijkstra over the dense graph on random
    /// multi-floor buildings, from base and interpolated starts, with closed edges and banks.
    #[test]
    fn hierarchical_equals_flat_dijkstra(
        floors in 1u16..4,
        pts in proptest::collection::vec((0.0f64..6.0, 0.0f64..6.0, 0u16..4), 4..14),
        picks in proptest::collection::vec((0usize..14, 0usize..14, proptest::bool::weighted(0.2)), 3..30),
        lifts in proptest::collection::vec((0usize..14, 0u8..2), 0..9),
        start in 0usize..10_000, goal in 0usize..14, closed in proptest::collection::vec(0usize..30, 0..3),
        bank_closed in proptest::bool::weighted(0.2), goal_pose in 0usize..10_000,
    ) {
        let g = random_building(floors, &pts, &picks, &lifts);
        let n = g.nodes.len();
        let n_edges = g.edges.len();
        // Short rides, so that changing banks on the way (drive between two banks' nodes) pays.
        let elevator = ElevatorModel { expected_wait_s: 2.0, doors_s: 1.0, boarding_s: 1.0, ..ElevatorModel::default() };
        let mut planner = Planner::new(g, &PlannerOptions { elevator, ..PlannerOptions::default() }).unwrap();
        for &e in &closed {
            // (A building without edges has none to close.)
            let _ = planner.set_edge_closed(e % n_edges.max(1), true);
        }
        // Random buildings may have no node of bank0: then there is nothing to close.
        let _ = planner.set_bank_closed("bank0", bank_closed);
        let picked = &planner.dense().nodes[start % planner.dense().nodes.len()];
        // The dense node a pose there snaps to (another node may share its position).
        let from = planner.snap(picked.floor, picked.position, 1e-9).unwrap();
        let goal = goal % n;
        let want = flat_time(&planner, from, goal);
        let d = &planner.dense().nodes[from];
        let got = if d.base.is_some() {
            planner.route(from, goal)
        } else {
            planner.route_from_pose(d.floor, d.position, 1e-9, goal)
        };
        match got {
            Ok(r) => {
                prop_assert!((r.time_s - want).abs() < 1e-6, "{} vs flat {}", r.time_s, want);
                check_route(&planner, &r)?;
            }
            Err(PlanError::NoRoute { .. }) => prop_assert!(want.is_infinite(), "no route but flat {want}"),
            Err(e) => prop_assert!(false, "{e}"),
        }
        // To a pose (between base nodes, on any floor): the same, and the path ends there.
        let aim = &planner.dense().nodes[goal_pose % planner.dense().nodes.len()];
        let to = planner.snap(aim.floor, aim.position, 1e-9).unwrap();
        let want = flat_time(&planner, from, to);
        match planner.route_between_poses((d.floor, d.position), (aim.floor, aim.position), 1e-9) {
            Ok(r) => {
                prop_assert!((r.time_s - want).abs() < 1e-6, "to a pose: {} vs flat {}", r.time_s, want);
                check_route(&planner, &r)?;
                // A floor leg that starts (ends) the route starts at the start (ends at the goal).
                if let Some(Leg::Floor { path, .. }) = r.legs.first() {
                    prop_assert_eq!(path[0], d.position);
                }
                if let Some(Leg::Floor { path, .. }) = r.legs.last() {
                    prop_assert_eq!(*path.last().unwrap(), planner.dense().nodes[to].position);
                }
            }
            Err(PlanError::NoRoute { .. }) => prop_assert!(want.is_infinite(), "no route to the pose but flat {want}"),
            Err(e) => prop_assert!(false, "{e}"),
        }
        // Reopening restores the unclosed optimum.
        for &e in &closed {
            let _ = planner.set_edge_closed(e % n_edges.max(1), false);
        }
        let _ = planner.set_bank_closed("bank0", false);
        if let Ok(r) = planner.route(goal, n - 1 - goal.min(n - 1)) {
            prop_assert!((r.time_s - flat_time(&planner, goal, n - 1 - goal.min(n - 1))).abs() < 1e-6);
        }
    }
}

/// Floors of `m` nodes each (a chain plus random extra edges, some one-way); bank "low"
/// serves floors 0..=`split`, bank "high" floors `split`.. (a transfer on the way up), bank
/// "slow" every floor with a long wait.
fn transfer_building(
    floors: u16,
    pts: &[(f64, f64)],
    extra: &[(usize, usize, bool)],
    lifts: &[usize],
    split: u16,
) -> Graph {
    let m = pts.len();
    let mut g = Graph {
        floors: (0..floors).map(|k| Floor { name: k.to_string(), elevation_m: k as f64 * 3.0 }).collect(),
        ..Graph::default()
    };
    for f in 0..floors {
        let base = g.nodes.len();
        for (i, &(x, y)) in pts.iter().enumerate() {
            let (x, y) = (x + f as f64 * 0.37, y - f as f64 * 0.21);
            g.nodes.push(Node {
                id: (f as usize * 100 + i) as i64,
                floor: FloorId(f),
                position: [x, y],
                kind: NodeKind::Ordinary,
                name: None,
            });
        }
        for i in 1..m {
            g.edges.push(Edge { from: base + i - 1, to: base + i, bidirectional: true, speed_limit: None });
        }
        for &(a, b, one_way) in extra {
            if a % m != b % m {
                g.edges.push(Edge { from: base + a % m, to: base + b % m, bidirectional: !one_way, speed_limit: None });
            }
        }
        let lift = |k: usize| base + lifts[(f as usize * 3 + k) % lifts.len()] % m;
        if f <= split {
            g.nodes[lift(0)].kind = NodeKind::Elevator { bank: "low".into(), car: "low".into() };
        }
        if f >= split {
            g.nodes[lift(1)].kind = NodeKind::Elevator { bank: "high".into(), car: "high".into() };
        }
        g.nodes[lift(2)].kind = NodeKind::Elevator { bank: "slow".into(), car: "slow".into() };
    }
    g.banks.insert("low".into(), (0..=split).map(FloorId).collect());
    g.banks.insert("high".into(), (split..floors).map(FloorId).collect());
    g.banks.insert("slow".into(), (0..floors).map(FloorId).collect());
    g
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 150, ..ProptestConfig::default() })]
    /// Up through a transfer between banks: equal to the flat Dijkstra, legs consistent.
    #[test]
    fn transfers_equal_flat_dijkstra(
        floors in 3u16..6,
        pts in proptest::collection::vec((0.0f64..8.0, 0.0f64..8.0), 3..7),
        extra in proptest::collection::vec((0usize..7, 0usize..7, proptest::bool::weighted(0.3)), 0..6),
        lifts in proptest::collection::vec(0usize..7, 1..6),
        split in 1u16..4, start in 0usize..10_000, goal in 0usize..7, slow_wait in 20.0f64..200.0,
    ) {
        let split = split.min(floors - 2);
        let g = transfer_building(floors, &pts, &extra, &lifts, split);
        let mut banks = std::collections::BTreeMap::new();
        banks.insert("slow".to_string(), ElevatorModel { expected_wait_s: slow_wait, ..ElevatorModel::default() });
        let planner = Planner::new(g, &PlannerOptions { banks, ..PlannerOptions::default() }).unwrap();
        let floor0: Vec<usize> = (0..planner.dense().nodes.len()).filter(|&i| planner.dense().nodes[i].floor == FloorId(0)).collect();
        let picked = &planner.dense().nodes[floor0[start % floor0.len()]];
        let from = planner.snap(picked.floor, picked.position, 1e-9).unwrap();
        let goal = (floors as usize - 1) * pts.len() + goal % pts.len();
        let want = flat_time(&planner, from, goal);
        let r = planner.route_from_pose(FloorId(0), planner.dense().nodes[from].position, 1e-9, goal);
        match r {
            Ok(r) => {
                prop_assert!((r.time_s - want).abs() < 1e-6, "{} vs flat {}", r.time_s, want);
                check_route(&planner, &r)?;
            }
            Err(e) => prop_assert!(want.is_infinite(), "{e} but flat {want}"),
        }
    }
}

/// Delivery orders of the 15 days of Table 2 on the simulator's building B (8 floors,
/// rooms k01-k16, one bank of two cars, the dock on floor 8), several room choices per day.
#[test]
fn table2_tours_on_the_simulated_building_b() {
    let Some(csv) = storey_testdata::file("field-test", "table2.csv") else { return };
    let spec = storey_sim::BuildingSpec::builtin("B").unwrap();
    let planner =
        Planner::new(storey_sim::building_graph(&storey_sim::World::new(spec)), &PlannerOptions::default()).unwrap();
    assert!(validate(planner.graph()).errors.is_empty());
    let dock = planner.find("dock").unwrap();
    let (mut ours, mut sorted, mut better) = (0.0, 0.0, 0);
    let mut n = 1usize;
    for line in std::fs::read_to_string(csv).unwrap().lines().skip(1) {
        let cols: Vec<&str> = line.split(',').collect();
        for tour in cols[3].split_whitespace() {
            for _choice in 0..3 {
                let floors: Vec<&str> = tour.split('-').collect();
                let stops: Vec<usize> = floors[1..floors.len() - 1]
                    .iter()
                    .map(|f| {
                        n = (n * 5 + 3) % 97;
                        let room = if *f == "8" { n % 14 + 1 } else { n % 16 + 1 };
                        planner.find(&format!("{f}{room:02}")).unwrap()
                    })
                    .collect();
                let t = planner.order(dock, &stops).unwrap();
                assert!(
                    t.time_s <= t.descending_floor_time_s + 1e-9,
                    "{}: {} > {}",
                    cols[0],
                    t.time_s,
                    t.descending_floor_time_s
                );
                // Every leg of the tour is a real route: to another floor always through a ride.
                let mut at = dock;
                for &s in t.order.iter().chain([&dock]) {
                    let r = planner.route(at, s).unwrap();
                    let rides = r.legs.iter().filter(|l| matches!(l, Leg::Elevator { .. })).count();
                    let same = planner.graph().nodes[at].floor == planner.graph().nodes[s].floor;
                    assert_eq!(
                        rides,
                        usize::from(!same),
                        "{:?} -> {:?}",
                        planner.graph().nodes[at].name,
                        planner.graph().nodes[s].kind
                    );
                    for l in &r.legs {
                        if let Leg::Elevator { entry, exit, .. } = l {
                            let car = |i: usize| {
                                planner.graph().nodes[i].name.clone().unwrap().split('@').next().unwrap().to_owned()
                            };
                            assert_eq!(car(*entry), car(*exit), "a ride stays in its car");
                        }
                    }
                    at = s;
                }
                better += usize::from(t.time_s + 1e-6 < t.descending_floor_time_s);
                ours += t.time_s;
                sorted += t.descending_floor_time_s;
            }
        }
    }
    eprintln!(
        "Table 2 tours x 3 room choices on the simulated building B: planned {ours:.0} s, descending-floor sort {sorted:.0} s, shorter on {better} tours"
    );
    assert!(ours <= sorted);
}

/// Building B's bank A has two cars (A1, A2; nodes `A1@FLOOR`, `A2@FLOOR`): a ride stays in
/// one car, a car out of service is avoided, both out means no route to another floor.
#[test]
fn a_car_out_of_service_is_avoided() {
    let spec = storey_sim::BuildingSpec::builtin("B").unwrap();
    let mut planner =
        Planner::new(storey_sim::building_graph(&storey_sim::World::new(spec)), &PlannerOptions::default()).unwrap();
    let (dock, room) = (planner.find("dock").unwrap(), planner.find("412").unwrap());
    let car_of = |p: &Planner, r: &Route| {
        r.legs
            .iter()
            .find_map(|l| match l {
                Leg::Elevator { entry, .. } => match &p.graph().nodes[*entry].kind {
                    NodeKind::Elevator { car, .. } => Some(car.clone()),
                    _ => None,
                },
                _ => None,
            })
            .unwrap()
    };
    let best = planner.route(dock, room).unwrap();
    let car = car_of(&planner, &best);
    let other = if car == "A1" { "A2" } else { "A1" };
    assert_eq!(planner.set_car_closed(&car, true), Ok(8), "one node per floor");
    let detour = planner.route(dock, room).unwrap();
    assert_eq!(car_of(&planner, &detour), other);
    assert!(detour.time_s >= best.time_s);
    eprintln!(
        "dock -> 412: car {car} {:.1} s; with {car} out of service car {other} {:.1} s",
        best.time_s, detour.time_s
    );
    planner.set_car_closed(other, true).unwrap();
    assert!(matches!(planner.route(dock, room), Err(PlanError::NoRoute { .. })));
    assert!(matches!(planner.set_car_closed("Z9", true), Err(PlanError::UnknownNode(_))));
    planner.set_car_closed(&car, false).unwrap();
    planner.set_car_closed(other, false).unwrap();
    assert_eq!(planner.route(dock, room).unwrap(), best);
}
