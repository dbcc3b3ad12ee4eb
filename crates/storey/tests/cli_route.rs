//! `storey route` and `storey route order` on the imported Open-RMF hotel.

mod common;
use common::storey;

#[test]
fn route_and_order_on_the_hotel() {
    let Some(file) = storey_testdata::file("buildings/rmf", "hotel.building.yaml") else { return };
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("hotel");
    assert!(storey(&["map", "import-rmf", file.to_str().unwrap(), map.to_str().unwrap()]).status.success());
    let m = map.to_str().unwrap();
    let r = storey(&["route", "--map", m, "--from", "lobby", "--to", "L3_room15", "--json"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let route: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let j = &route;
    let kinds: Vec<&str> = j["legs"].as_array().unwrap().iter().map(|l| l["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["floor", "elevator", "floor"]);
    assert_eq!((j["legs"][1]["from"].as_str(), j["legs"][1]["to"].as_str()), (Some("L1"), Some("L3")));
    let sum: f64 = j["legs"].as_array().unwrap().iter().map(|l| l["length_m"].as_f64().unwrap()).sum();
    assert!((sum - j["length_m"].as_f64().unwrap()).abs() < 1e-6);
    let o = storey(&[
        "route",
        "order",
        "--map",
        m,
        "--start",
        "deliverybot_charger",
        "--rooms",
        "L3_room15,L2_room1,kitchen,L3_room1",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["order"].as_array().unwrap().len(), 4);
    assert!(j["time_s"].as_f64().unwrap() <= j["descending_floor_time_s"].as_f64().unwrap() + 1e-9);
    // Issue 17.1: no rooms was a panic in the delivery order.
    let none = storey(&["route", "order", "--map", m, "--start", "deliverybot_charger"]);
    assert_eq!(none.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&none.stderr).contains("--rooms"), "{}", String::from_utf8_lossy(&none.stderr));
    let bad = storey(&["route", "--map", m, "--from", "lobby", "--to", "nowhere"]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("nowhere"));
    assert_eq!(storey(&["route", "--map", m, "--from", "lobby"]).status.code(), Some(1));
    // From a pose half a metre off the lobby node: the same route, a little longer.
    let lobby = &route["legs"][0]["nodes"][0];
    let pose = format!("L1@{},{}", lobby[0].as_f64().unwrap() + 0.3, lobby[1].as_f64().unwrap() + 0.4);
    let r = storey(&["route", "--map", m, "--from", &pose, "--to", "L3_room15", "--json"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let k: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let (a, b) = (k["length_m"].as_f64().unwrap(), route["length_m"].as_f64().unwrap());
    assert!((a - b).abs() < 1.0, "{a} vs {b}");
    for (bad, says) in [("L1@1000,1000", "from the graph"), ("L9@0,0", "no floor"), ("L1@x,y", "FLOOR@X,Y")] {
        let out = storey(&["route", "--map", m, "--from", bad, "--to", "L3_room15"]);
        assert_eq!(out.status.code(), Some(1), "{bad}");
        assert!(String::from_utf8_lossy(&out.stderr).contains(says), "{bad}: {}", String::from_utf8_lossy(&out.stderr));
    }
}
