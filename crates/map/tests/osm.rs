//! OSM XML on the real JOSM-drawn and extracted files of `shared/data/buildings/osm`:
//! counts from the README, and read -> write -> read identical (ids, attributes, unknown
//! tags, relations).

use storey_map::*;

#[test]
fn real_osm_files_read_with_their_counts_and_round_trip() {
    let Some(dir) = storey_testdata::dir("buildings/osm") else { return };
    for (file, nodes, ways, relations) in [
        ("ropod_brsu.osm", 3250, 1202, 278),
        ("kosmindoormap_cologne-central.osm", 1137, 145, 109),
        ("kosmindoormap_paris-gare-de-lyon.osm", 1082, 167, 54),
    ] {
        let text = std::fs::read_to_string(dir.join(file)).unwrap();
        let doc = read_osm(&text, file).unwrap();
        assert_eq!((doc.nodes.len(), doc.ways.len(), doc.relations.len()), (nodes, ways, relations), "{file}");
        let again = read_osm(&write_osm(&doc), "rewritten").unwrap();
        assert_eq!(again, doc, "{file}: content changed in a round trip");
    }
    let text = std::fs::read_to_string(dir.join("ropod_brsu.osm")).unwrap();
    let doc = read_osm(&text, "ropod").unwrap();
    let elevator = doc.nodes.iter().find(|n| tag(&n.tags, "highway") == Some("elevator")).expect("an elevator node");
    assert_eq!(tag(&elevator.tags, "levels").map(|l| l.trim_end_matches(';')), Some("0;1;2"));
    assert!(doc.ways.iter().filter(|w| tag(&w.tags, "highway") == Some("local-way")).count() >= 200);
}

#[test]
fn josm_edits_survive() {
    let text = r#"<?xml version='1.0' encoding='UTF-8'?>
<osm version='0.6' upload='false' generator='JOSM'>
  <node id='-101' action='modify' visible='true' lat='50.7' lon='7.1'>
    <tag k='storey:kind' v='destination' />
    <tag k='ref' v='201' />
    <tag k='note' v='a &amp; b &lt;c&gt; "q"' />
  </node>
  <node id='42' version='3' action='delete' lat='50.70001' lon='7.10002' />
  <way id='-5' action='modify'><nd ref='-101' /><nd ref='42' /><tag k='highway' v='corridor' /></way>
  <relation id='7' version='1'><member type='node' ref='42' role='elevator'/><tag k='type' v='level'/></relation>
</osm>"#;
    let doc = read_osm(text, "edit.osm").unwrap();
    assert_eq!(doc.nodes[0].id, -101);
    assert_eq!(tag(&doc.nodes[0].tags, "note"), Some("a & b <c> \"q\""));
    assert_eq!(doc.nodes[1].attrs, vec![("version".to_string(), "3".to_string()), ("action".into(), "delete".into())]);
    assert_eq!(doc.root[1], ("upload".to_string(), "false".to_string()));
    let again = read_osm(&write_osm(&doc), "again").unwrap();
    assert_eq!(again, doc);
}

/// NaN, infinities and points off the globe are refused with the node's line (before,
/// `lat='NaN'` was read and reached every distance; `map check` reported nothing).
#[test]
fn coordinates_that_are_not_finite_or_off_the_globe_are_refused_with_their_line() {
    for (lat, lon) in [("NaN", "2"), ("1", "inf"), ("-inf", "2"), ("91", "2"), ("1", "-180.5"), ("1e400", "2")] {
        let text = format!("<osm>\n  <node id='1' lat='1' lon='1'/>\n  <node id='2' lat='{lat}' lon='{lon}'/>\n</osm>");
        let e = read_osm(&text, "bad.osm").unwrap_err().to_string();
        assert!(e.contains("bad.osm") && e.contains("line 3") && e.contains("finite"), "{lat} {lon}: {e}");
    }
    assert!(read_osm("<osm><node id='1' lat='-90' lon='180'/></osm>", "edge.osm").is_ok());
}

#[test]
fn broken_xml_names_the_file_and_line() {
    let e = read_osm("<osm>\n  <node id='1' lat='x' lon='2'/>\n</osm>", "bad.osm").unwrap_err().to_string();
    assert!(e.contains("bad.osm") && e.contains("line 2") && e.contains("lat `x`"), "{e}");
    let e = read_osm("<osm>\n<node id='1' lat='1' lon='2'>\n<tag k='a'/>", "cut.osm").unwrap_err().to_string();
    assert!(e.contains("cut.osm"), "{e}");
    let e = read_osm("<osm><way id='q'></way></osm>", "id.osm").unwrap_err().to_string();
    assert!(e.contains("id `q`"), "{e}");
}

#[test]
fn ropod_imports_as_levels_0_and_2_joined_by_the_elevator() {
    let Some(path) = storey_testdata::file("buildings/osm", "ropod_brsu.osm") else { return };
    let doc = read_osm(&std::fs::read_to_string(&path).unwrap(), "ropod").unwrap();
    let (g, _) = graph_from_osm(&doc, "ropod", None).unwrap();
    let names: Vec<&str> = g.floors.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["0", "2"]);
    let elevators: Vec<&Node> = g.nodes.iter().filter(|n| matches!(n.kind, NodeKind::Elevator { .. })).collect();
    assert_eq!(elevators.len(), 2, "the elevator's topology node on each level");
    assert!(elevators.iter().all(|n| n.id == 1307 && n.kind == NodeKind::Elevator { bank: "BRSU_A_E1".into(), car: "BRSU_A_E1".into() }));
    assert_eq!(g.banks.get("BRSU_A_E1"), Some(&vec![FloorId(0), FloorId(1)]), "claims 0;1;2, mapped floors 0 and 2");
    // The elevator's component spans level 0 and level 2: the floors are joined through it.
    let comps = g.components();
    let lift = comps.iter().find(|c| c.iter().any(|&i| matches!(g.nodes[i].kind, NodeKind::Elevator { .. }))).unwrap();
    let on = |f: u16| lift.iter().filter(|&&i| g.nodes[i].floor == FloorId(f)).count();
    assert!(on(0) > 20 && on(1) > 10, "level 0: {}, level 2: {}", on(0), on(1));
    let r = validate(&g);
    assert!(!r.errors.iter().any(|e| e.contains("crosses floors")), "{:?}", r.errors);
}

#[test]
fn rmf_graph_through_osm_and_back() {
    let Some(path) = storey_testdata::file("buildings/rmf", "hotel.building.yaml") else { return };
    let g = import_rmf_file(&path).unwrap();
    let proj = Projection { lat0: 50.78, lon0: 7.18 };
    let text = write_osm(&osm_from_graph(&g, &proj));
    let (back, _) = graph_from_osm(&read_osm(&text, "hotel.osm").unwrap(), "hotel.osm", Some(proj)).unwrap();
    assert_eq!(
        back.floors.iter().map(|f| &f.name).collect::<Vec<_>>(),
        g.floors.iter().map(|f| &f.name).collect::<Vec<_>>()
    );
    assert_eq!(back.nodes.len(), g.nodes.len());
    assert_eq!(back.edges.len(), g.edges.len());
    assert_eq!(back.banks, g.banks);
    // Every node comes back at its position (mm) with its kind; match by id.
    for n in &g.nodes {
        let m = back.nodes.iter().find(|m| m.id == n.id && m.floor == n.floor).expect("same id");
        assert_eq!(m.kind, n.kind, "node {}", n.id);
        let d = ((m.position[0] - n.position[0]).powi(2) + (m.position[1] - n.position[1]).powi(2)).sqrt();
        assert!(d < 1e-3, "node {} moved {d} m", n.id);
    }
    // Bad levels are errors naming the way.
    let bad = r#"<osm><node id='1' lat='50' lon='7'/><node id='2' lat='50.0001' lon='7'/><way id='9'><nd ref='1'/><nd ref='2'/><tag k='highway' v='corridor'/><tag k='level' v='first'/></way></osm>"#;
    let e = graph_from_osm(&read_osm(bad, "b.osm").unwrap(), "b.osm", None).unwrap_err().to_string();
    assert!(e.contains("b.osm") && e.contains("way 9") && e.contains("level `first`"), "{e}");
    let missing = r#"<osm><node id='1' lat='50' lon='7'/><way id='9'><nd ref='1'/><nd ref='3'/><tag k='highway' v='corridor'/><tag k='level' v='0'/></way></osm>"#;
    let e = graph_from_osm(&read_osm(missing, "m.osm").unwrap(), "m.osm", None).unwrap_err().to_string();
    assert!(e.contains("way 9") && e.contains("node 3"), "{e}");
}

/// The documented example reads as the doc says (docs/osm-tagging.md).
#[test]
fn the_documented_example_reads_as_documented() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/example-floor.osm");
    let doc = read_osm(&std::fs::read_to_string(path).unwrap(), "example").unwrap();
    let (g, _) = graph_from_osm(&doc, "example", None).unwrap();
    assert_eq!(g.floors.len(), 1);
    let kind = |id: i64| &g.nodes.iter().find(|n| n.id == id).unwrap().kind;
    assert_eq!(kind(-1), &NodeKind::EndPoint);
    assert_eq!(kind(-2), &NodeKind::Intersection { branches: 4 });
    assert_eq!(kind(-3), &NodeKind::Destination { room: "201".into() });
    assert_eq!(kind(-5), &NodeKind::Elevator { bank: "A".into(), car: "A1".into() });
    let r = validate(&g);
    assert!(r.errors.is_empty(), "{:?}", r.errors);
    // 0.00014 deg of longitude at 50 deg N is 10.0 m.
    let x = |id: i64| g.nodes.iter().find(|n| n.id == id).unwrap().position[0];
    assert!(((x(-3) - x(-1)) - 20.02).abs() < 0.05, "{}", x(-3) - x(-1));
}

/// A car is data (`storey:car`), not a naming convention: two cars of one bank on two
/// levels, their stops named anything; each stop's hall is its neighbour; the car is
/// written back; a car with two stops on one floor or in two banks is an error.
#[test]
fn elevator_cars_are_data_read_written_and_checked() {
    let node = |id: i64, lat: f64, level: u16, tags: &str| {
        format!("<node id='{id}' lat='{lat}' lon='7'><tag k='level' v='{level}'/>{tags}</node>")
    };
    let lift = |car: &str| {
        format!(
            "<tag k='highway' v='elevator'/><tag k='storey:bank' v='East'/><tag k='storey:car' v='{car}'/><tag k='name' v='the lift on the left'/>"
        )
    };
    let way = |id: i64, a: i64, b: i64, level: u16| {
        format!(
            "<way id='{id}'><nd ref='{a}'/><nd ref='{b}'/><tag k='highway' v='corridor'/><tag k='level' v='{level}'/></way>"
        )
    };
    let mut xml = String::from("<osm version='0.6'>");
    for level in 0..2u16 {
        let b = 100 * (level as i64 + 1);
        xml += &node(b + 1, 50.0, level, &lift("E1"));
        xml += &node(b + 2, 50.00002, level, "");
        xml += &node(b + 3, 50.0001, level, &lift("E2"));
        xml += &node(b + 4, 50.00008, level, "");
        xml += &node(b + 5, 50.00005, level, "<tag k='ref' v='room'/>");
        xml += &way(b + 10, b + 1, b + 2, level);
        xml += &way(b + 11, b + 2, b + 5, level);
        xml += &way(b + 12, b + 5, b + 4, level);
        xml += &way(b + 13, b + 4, b + 3, level);
    }
    xml += "</osm>";
    let xml = xml.replacen("<tag k='ref' v='room'/>", "<tag k='ref' v='101'/>", 1).replacen(
        "<tag k='ref' v='room'/>",
        "<tag k='ref' v='201'/>",
        1,
    );
    let (g, proj) = graph_from_osm(&read_osm(&xml, "cars.osm").unwrap(), "cars.osm", None).unwrap();
    let at = |id: i64| g.nodes.iter().position(|n| n.id == id).unwrap();
    assert_eq!(g.nodes[at(203)].kind, NodeKind::Elevator { bank: "East".into(), car: "E2".into() });
    let f1 = g.nodes[at(201)].floor;
    assert_eq!(g.car_stop("E1", f1), Some(at(201)));
    assert_eq!(g.car_stop("E3", f1), None);
    assert_eq!(g.hall_of(at(201)), Some(at(202)));
    assert_eq!(g.hall_of(at(203)), Some(at(204)));
    assert_eq!(g.hall_of(at(202)), None, "not an elevator node");
    assert!(validate(&g).errors.is_empty(), "{:?}", validate(&g).errors);
    // Written back with the car, read again the same.
    let text = write_osm(&osm_from_graph(&g, &proj));
    assert!(text.contains("storey:car"), "{text}");
    let (back, _) = graph_from_osm(&read_osm(&text, "again.osm").unwrap(), "again.osm", Some(proj)).unwrap();
    let kinds = |g: &Graph| g.nodes.iter().map(|n| (n.id, n.kind.clone())).collect::<Vec<_>>();
    assert_eq!(kinds(&back), kinds(&g));
    // Without `storey:car` the bank is the car.
    let plain = xml.replace("<tag k='storey:car' v='E1'/>", "").replace("<tag k='storey:car' v='E2'/>", "");
    let (p, _) = graph_from_osm(&read_osm(&plain, "plain.osm").unwrap(), "plain.osm", None).unwrap();
    assert_eq!(p.nodes[at(101)].kind, NodeKind::Elevator { bank: "East".into(), car: "East".into() });
    assert!(
        validate(&p).errors.iter().any(|e| e.contains("car East has several stops on floor")),
        "two cars named alike: {:?}",
        validate(&p).errors
    );
    // One car in two banks.
    let mut two = g.clone();
    two.nodes[at(103)].kind = NodeKind::Elevator { bank: "West".into(), car: "E1".into() };
    two.banks.insert("West".into(), vec![f1]);
    let errors = validate(&two).errors;
    assert!(errors.iter().any(|e| e.contains("car E1 is of bank")), "{errors:?}");
}
