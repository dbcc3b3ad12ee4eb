//! Open-RMF maps of `shared/data/buildings/rmf` imported into the graph (README counts).

use storey_map::*;

fn load(name: &str) -> Option<Graph> {
    storey_testdata::file("buildings/rmf", name).map(|p| import_rmf_file(&p).unwrap())
}

#[test]
fn hotel_has_three_floors_two_lifts_75_nodes_122_edges() {
    let Some(g) = load("hotel.building.yaml") else { return };
    let names: Vec<&str> = g.floors.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["L1", "L2", "L3"]);
    assert_eq!(g.floors.iter().map(|f| f.elevation_m).collect::<Vec<_>>(), [0.0, 8.0, 16.0]);
    assert_eq!(g.nodes.len(), 75);
    assert_eq!(g.edges.len(), 122);
    assert!(g.edges.iter().all(|e| e.bidirectional));
    let all: Vec<FloorId> = (0..3).map(FloorId).collect();
    assert_eq!(g.banks.get("Lift1"), Some(&all));
    assert_eq!(g.banks.get("Lift2"), Some(&all));
    for bank in ["Lift1", "Lift2"] {
        for f in &all {
            let n = g
                .nodes
                .iter()
                .filter(|n| n.floor == *f && n.kind == NodeKind::Elevator { bank: bank.into(), car: bank.into() })
                .count();
            assert_eq!(n, 1, "{bank} on floor {f:?}");
        }
    }
    let docks = g.nodes.iter().filter(|n| n.kind == NodeKind::Dock).count();
    assert_eq!(docks, 4, "the four chargers");
    // The 3.4 m measurement sets the scale: lanes are metres long, not pixels.
    let lens: Vec<f64> = g
        .edges
        .iter()
        .map(|e| {
            let (a, b) = (g.nodes[e.from].position, g.nodes[e.to].position);
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
        })
        .collect();
    assert!(lens.iter().all(|&l| l > 0.3 && l < 40.0), "{lens:?}");
    let report = validate(&g);
    assert!(report.errors.is_empty(), "{:?}", report.errors);
    // Every named node on a lane reaches every other, across floors through the lifts.
    let comps = g.components();
    let named: Vec<usize> = (0..g.nodes.len()).filter(|&i| g.nodes[i].name.is_some()).collect();
    let comp_of = |i: usize| comps.iter().position(|c| c.contains(&i)).unwrap();
    assert!(named.iter().all(|&i| comp_of(i) == comp_of(named[0])), "{} components", comps.len());
    let dense = interpolate(&g, 0.5);
    assert!(dense.links.iter().all(|l| l.2 <= 0.5 + 1e-9));
    let total: f64 = lens.iter().sum();
    let dense_total: f64 = dense.links.iter().map(|l| l.2).sum();
    assert!((total - dense_total).abs() < 1e-6);
}

#[test]
fn office_imports_as_one_floor() {
    let Some(g) = load("office.building.yaml") else { return };
    assert_eq!(g.floors.len(), 1);
    assert_eq!(g.edges.len(), 30);
    assert!(g.banks.is_empty());
    assert!(validate(&g).errors.is_empty());
}

#[test]
fn bad_maps_name_the_element() {
    let lane_to_nowhere = "levels:\n  L1:\n    elevation: 0\n    vertices:\n      - [0, 0, 0, a]\n      - [10, 0, 0, b]\n    lanes:\n      - [0, 7, {bidirectional: [4, true]}]\n";
    let e = import_rmf(lane_to_nowhere, "x.building.yaml").unwrap_err().to_string();
    assert!(e.contains("x.building.yaml") && e.contains("level L1 lane 0") && e.contains("vertex 7"), "{e}");
    let bad_level = "levels:\n  L1:\n    elevation: high\n";
    let e = import_rmf(bad_level, "y.yaml").unwrap_err().to_string();
    assert!(e.contains("level L1") && e.contains("elevation"), "{e}");
    let e = import_rmf("levels: [unclosed", "z.yaml").unwrap_err().to_string();
    assert!(e.starts_with("z.yaml"), "{e}");
    // Four-element vertices (no parameters) parse (in image pixels without a measurement:
    // the scale is given).
    let ok = "levels:\n  L1:\n    vertices:\n      - [0, 0, 0, a]\n      - [3, 4, 0, '']\n    lanes:\n      - [0, 1, {bidirectional: [4, true]}]\n";
    let g = storey_map::import_rmf_with(ok, "ok.yaml", &storey_map::RmfOptions { scale_m_per_px: Some(0.05) }).unwrap();
    assert_eq!(g.nodes.len(), 2);
    assert_eq!(g.nodes[1].kind, NodeKind::EndPoint);
}

#[test]
fn validation_catches_what_the_issue_lists() {
    let node = |id, floor, x: f64, kind| Node { id, floor: FloorId(floor), position: [x, 0.0], kind, name: None };
    let g = Graph {
        floors: vec![Floor { name: "1".into(), elevation_m: 0.0 }, Floor { name: "2".into(), elevation_m: 4.0 }],
        nodes: vec![
            node(10, 0, 0.0, NodeKind::EndPoint),
            node(11, 0, 1.0, NodeKind::Intersection { branches: 3 }),
            node(12, 0, 2.0, NodeKind::Destination { room: "201".into() }),
            node(13, 1, 0.0, NodeKind::Destination { room: "201".into() }),
            node(14, 1, 5.0, NodeKind::Elevator { bank: "A".into(), car: "A".into() }),
            node(15, 0, 9.0, NodeKind::EndPoint),
        ],
        edges: vec![
            Edge { from: 0, to: 1, bidirectional: true, speed_limit: None },
            Edge { from: 1, to: 2, bidirectional: true, speed_limit: None },
            Edge { from: 2, to: 3, bidirectional: true, speed_limit: None },
            Edge { from: 0, to: 5, bidirectional: true, speed_limit: None },
        ],
        banks: [("A".to_string(), vec![FloorId(0), FloorId(1)])].into(),
    };
    let r = validate(&g);
    let all = r.errors.join("\n");
    assert!(all.contains("node 11: intersection with 3 branches has 2 edges"), "{all}");
    assert!(all.contains("node 10: end-point with 2 edges"), "{all}");
    assert!(all.contains("bank A claims floor 1 but has no elevator node there"), "{all}");
    assert!(all.contains("room 201 is the destination of several nodes: 12, 13"), "{all}");
    assert!(all.contains("edge 12 - 13 crosses floors"), "{all}");
    assert!(r.warnings.iter().any(|w| w.contains("not connected") && w.contains("14")), "{:?}", r.warnings);
}
