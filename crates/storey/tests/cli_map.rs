//! `storey map import-rmf / import-osm / check` on the real maps, and bad bundles.

use std::process::{Command, Output};

fn storey(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_storey")).args(args).output().expect("run storey")
}

#[test]
fn hotel_bundle_checks_clean() {
    let Some(file) = storey_testdata::file("buildings/rmf", "hotel.building.yaml") else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("hotel");
    let r = storey(&["map", "import-rmf", file.to_str().unwrap(), out.to_str().unwrap()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let r = storey(&["map", "check", out.to_str().unwrap(), "--json"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let j: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let floors = j["floors"].as_array().unwrap();
    let got: Vec<(&str, f64, u64, u64)> = floors
        .iter()
        .map(|f| {
            (
                f["name"].as_str().unwrap(),
                f["elevation"].as_f64().unwrap(),
                f["nodes"].as_u64().unwrap(),
                f["edges"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(got, [("L1", 0.0, 41, 58), ("L2", 8.0, 17, 32), ("L3", 16.0, 17, 32)]);
    assert_eq!(j["elevator_banks"].as_array().unwrap().len(), 2);
    assert_eq!(j["errors"].as_array().unwrap().len(), 0);
    // A manifest naming a missing cloud file: exit 1, the file named.
    let manifest = out.join("storey-map.toml");
    let text =
        std::fs::read_to_string(&manifest).unwrap().replacen("name = \"L1\"", "name = \"L1\"\ncloud = \"L1.pcd\"", 1);
    std::fs::write(&manifest, text).unwrap();
    let r = storey(&["map", "check", out.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("L1.pcd"), "{}", String::from_utf8_lossy(&r.stderr));
}

#[test]
fn osm_import_keeps_the_file_and_errors_exit_1() {
    let Some(file) = storey_testdata::file("buildings/osm", "ropod_brsu.osm") else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ropod");
    assert!(storey(&["map", "import-osm", file.to_str().unwrap(), out.to_str().unwrap()]).status.success());
    assert_eq!(std::fs::read(out.join("graph.osm")).unwrap(), std::fs::read(&file).unwrap(), "kept byte for byte");
    let j: serde_json::Value =
        serde_json::from_slice(&storey(&["map", "check", out.to_str().unwrap(), "--json"]).stdout).unwrap();
    assert_eq!(j["elevator_banks"][0]["floors"], serde_json::json!(["0", "2"]));
    // An intersection whose branches disagree: check exits 1 with the node id.
    let bad = dir.path().join("bad.osm");
    std::fs::write(&bad, "<osm><node id='1' lat='50' lon='7'><tag k='storey:kind' v='intersection'/><tag k='storey:branches' v='3'/></node><node id='2' lat='50.0001' lon='7'/><way id='9'><nd ref='1'/><nd ref='2'/><tag k='highway' v='corridor'/><tag k='level' v='0'/></way></osm>").unwrap();
    let b = dir.path().join("bad");
    assert!(storey(&["map", "import-osm", bad.to_str().unwrap(), b.to_str().unwrap()]).status.success());
    let r = storey(&["map", "check", b.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stdout).contains("node 1: intersection with 3 branches has 1 edges"));
    assert_eq!(storey(&["map", "check", dir.path().join("nothing").to_str().unwrap()]).status.code(), Some(1));
}
