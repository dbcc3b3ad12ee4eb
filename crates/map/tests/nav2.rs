//! Nav2 route-server graphs of `shared/data/buildings/nav2_route` (README counts).

use storey_map::*;

#[test]
fn nav2_graphs_import_as_one_floor() {
    let Some(dir) = storey_testdata::dir("buildings/nav2_route") else { return };
    for (file, nodes, edge_features) in
        [("sample_graph.geojson", 9, 24), ("aws_graph.geojson", 40, 84), ("warehouse_graph.geojson", 96, 172)]
    {
        let g = import_nav2(&std::fs::read_to_string(dir.join(file)).unwrap(), file).unwrap();
        assert_eq!(g.floors.len(), 1, "{file}");
        assert_eq!(g.nodes.len(), nodes, "{file}");
        let directed: usize = g.edges.iter().map(|e| if e.bidirectional { 2 } else { 1 }).sum();
        assert_eq!(directed, edge_features, "{file}: every directed edge feature is kept");
        assert!(validate(&g).errors.is_empty(), "{file}: {:?}", validate(&g).errors);
    }
    let e = import_nav2(r#"{"features":[{"type":"Feature","properties":{"id":1,"startid":1,"endid":5},"geometry":{"type":"LineString","coordinates":[]}}]}"#, "n.geojson").unwrap_err().to_string();
    assert!(e.contains("n.geojson") && (e.contains("node 1") || e.contains("node 5")), "{e}");
}
