//! One test per defect found in storey-plan (issue numbers of the project's tracker).

use storey_plan::{PlanError, Planner, PlannerOptions};

/// The message of a planner that must not be made.
fn fails(r: Result<Planner, PlanError>) -> String {
    match r {
        Ok(_) => panic!("the planner was made"),
        Err(e) => e.to_string(),
    }
}

fn building_a() -> Planner {
    let spec = storey_sim::BuildingSpec::builtin("A").unwrap();
    Planner::new(storey_sim::building_graph(&storey_sim::World::new(spec)), &PlannerOptions::default()).unwrap()
}

/// Issue 17.1: `order` with no stops indexed past Held-Karp's table (a panic); it is the
/// empty tour. A stop the graph does not have is an error, not an index out of bounds.
#[test]
fn order_with_no_stops_is_the_empty_tour_and_unknown_stops_are_errors() {
    let p = building_a();
    let dock = p.find("101").unwrap();
    let t = p.order(dock, &[]).expect("empty tour");
    assert!(t.order.is_empty() && t.time_s == 0.0);
    let n = p.graph().nodes.len();
    assert!(matches!(p.order(dock, &[n + 5]), Err(PlanError::UnknownNode(_))));
    assert!(matches!(p.order(n, &[dock]), Err(PlanError::UnknownNode(_))));
}

/// Issue 17.7: a hand-built graph with an edge to a missing node panicked later, inside a
/// route; an elevator model with speed 0 gave NaN costs; a lane speed limit of 0 or less
/// silently became 1 mm/s. Each is an error from `Planner::new`, naming what is wrong.
#[test]
fn bad_graphs_and_settings_fail_when_the_planner_is_made() {
    use storey_map::{Edge, Floor, FloorId, Graph, Node, NodeKind};
    let node = |id, x: f64| Node { id, floor: FloorId(0), position: [x, 0.0], kind: NodeKind::EndPoint, name: None };
    let graph = |edges: Vec<Edge>| Graph {
        floors: vec![Floor { name: "1".into(), elevation_m: 0.0 }],
        nodes: vec![node(1, 0.0), node(2, 3.0)],
        edges,
        banks: Default::default(),
    };
    let edge = |to, speed_limit| Edge { from: 0, to, bidirectional: true, speed_limit };
    let o = PlannerOptions::default();
    Planner::new(graph(vec![edge(1, Some(0.5))]), &o).expect("a good graph");
    let e = fails(Planner::new(graph(vec![edge(7, None)]), &o));
    assert!(e.contains("edge 0") && e.contains("7"), "{e}");
    for v in [0.0, -1.0, f64::NAN] {
        let e = fails(Planner::new(graph(vec![edge(1, Some(v))]), &o));
        assert!(e.contains("speed_limit"), "{v}: {e}");
    }
    let mut g = graph(vec![edge(1, None)]);
    g.nodes[1].floor = FloorId(4);
    assert!(matches!(Planner::new(g, &o), Err(PlanError::InvalidGraph(_))));
    let stopped =
        PlannerOptions { elevator: storey_plan::ElevatorModel { speed_mps: 0.0, ..Default::default() }, ..o.clone() };
    let e = fails(Planner::new(graph(vec![edge(1, None)]), &stopped));
    assert!(e.contains("elevator.speed_mps"), "{e}");
    let mut banks = std::collections::BTreeMap::new();
    banks.insert("L".to_owned(), storey_plan::ElevatorModel { accel_mps2: f64::INFINITY, ..Default::default() });
    let e = fails(Planner::new(graph(vec![]), &PlannerOptions { banks, ..o }));
    assert!(e.contains("L.accel_mps2"), "{e}");
}
