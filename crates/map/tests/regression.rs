//! One test per defect found in storey-map (issue numbers of the project's tracker).

use storey_map::{Projection, graph_from_osm, read_osm, validate};

/// Issue 17.8: OSM XML whose root element is never closed imported with exit 0; a file
/// with no routable nodes imported and checked with no word. The first is a parse error
/// naming the file, the second an error of `validate`.
#[test]
fn unclosed_and_empty_osm_files_are_errors() {
    let ok = r#"<?xml version="1.0"?><osm version="0.6"><node id="-1" lat="0" lon="0"/></osm>"#;
    read_osm(ok, "ok.osm").expect("well-formed");
    let unclosed = r#"<?xml version="1.0"?><osm version="0.6"><node id="-1" lat="0" lon="0"/>"#;
    let e = read_osm(unclosed, "cut.osm").unwrap_err().to_string();
    assert!(e.contains("cut.osm") && e.contains("never closed"), "{e}");
    assert!(read_osm("<?xml version=\"1.0\"?>", "none.osm").unwrap_err().to_string().contains("no <osm> root"));
    let twice = r#"<osm version="0.6"></osm><osm version="0.6"></osm>"#;
    assert!(read_osm(twice, "two.osm").unwrap_err().to_string().contains("second <osm>"));
    let empty = read_osm(r#"<osm version="0.6"></osm>"#, "empty.osm").expect("well-formed");
    let (g, _) = graph_from_osm(&empty, "empty.osm", Some(Projection { lat0: 0.0, lon0: 0.0 })).expect("a graph");
    let report = validate(&g);
    assert!(report.errors.iter().any(|e| e.contains("no nodes")), "{report:?}");
}

/// Issue 17: `Bundle::load` took any 4×4 as `T_B_M`; a scaled, sheared or reflecting one
/// (a hand edit, a tool that writes a similarity) is an error naming the floor.
#[test]
fn a_manifest_transform_that_is_not_rigid_is_an_error() {
    let Some(file) = storey_testdata::file("buildings/rmf", "hotel.building.yaml") else { return };
    let dir = tempfile::tempdir().unwrap();
    let g = storey_map::import_rmf_file(&file).unwrap();
    storey_map::Bundle::create(dir.path(), &g, Projection { lat0: 0.0, lon0: 0.0 }, None).unwrap();
    storey_map::Bundle::load(dir.path()).expect("identity transforms load");
    let manifest = dir.path().join(storey_map::MANIFEST);
    let text = std::fs::read_to_string(&manifest).unwrap();
    let mut m: toml::Table = toml::from_str(&text).unwrap();
    let rot30 = [
        [0.8660254037844387, -0.5, 0.0, 1.0],
        [0.5, 0.8660254037844387, 0.0, 2.0],
        [0.0, 0.0, 1.0, 8.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    for (t, ok, says) in [
        (rot30, true, ""),
        (
            [[2.0, 0.0, 0.0, 0.0], [0.0, 2.0, 0.0, 0.0], [0.0, 0.0, 2.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
            false,
            "orthonormal",
        ),
        (
            [[1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
            false,
            "determinant",
        ),
        ([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.5, 1.0]], false, "last row"),
    ] {
        let floors = m.get_mut("floors").and_then(|f| f.as_array_mut()).unwrap();
        let rows =
            toml::Value::Array(t.iter().map(|r| toml::Value::Array(r.iter().map(|v| (*v).into()).collect())).collect());
        floors[1].as_table_mut().unwrap().insert("T_B_M".into(), rows);
        std::fs::write(&manifest, toml::to_string(&m).unwrap()).unwrap();
        match storey_map::Bundle::load(dir.path()) {
            Ok(_) => assert!(ok, "{t:?} loaded"),
            Err(e) => {
                let e = e.to_string();
                assert!(!ok && e.contains("T_B_M") && e.contains("floor L2") && e.contains(says), "{t:?}: {e}");
            }
        }
    }
}

/// Issue 17: an RMF level drawn on an image with no `measurements` was scaled 1.0 (pixels
/// read as metres). It is an error naming the level, unless the scale is given.
#[test]
fn an_rmf_level_without_measurements_needs_a_scale() {
    let level = |measured: bool| {
        let m = if measured { "    measurements:\n      - [0, 1, {distance: [3, 5.0]}]\n" } else { "" };
        format!(
            "coordinate_system: reference_image\nlevels:\n  L1:\n    elevation: 0\n    vertices:\n      - [0, 0, 0, \"a\"]\n      - [100, 0, 0, \"b\"]\n    lanes:\n      - [0, 1, {{bidirectional: [4, true]}}]\n{m}"
        )
    };
    let length = |g: &storey_map::Graph| {
        let (a, b) = (g.nodes[g.edges[0].from].position, g.nodes[g.edges[0].to].position);
        (a[0] - b[0]).hypot(a[1] - b[1])
    };
    let g = storey_map::import_rmf(&level(true), "measured.yaml").expect("a measured level");
    assert!((length(&g) - 5.0).abs() < 1e-9, "{}", length(&g));
    let e = storey_map::import_rmf(&level(false), "bare.yaml").unwrap_err().to_string();
    assert!(e.contains("bare.yaml") && e.contains("level L1") && e.contains("--scale"), "{e}");
    let o = storey_map::RmfOptions { scale_m_per_px: Some(0.02) };
    let g = storey_map::import_rmf_with(&level(false), "bare.yaml", &o).expect("with a scale");
    assert!((length(&g) - 2.0).abs() < 1e-9, "{}", length(&g));
    let bad = storey_map::RmfOptions { scale_m_per_px: Some(0.0) };
    assert!(storey_map::import_rmf_with(&level(false), "bare.yaml", &bad).is_err());
}
