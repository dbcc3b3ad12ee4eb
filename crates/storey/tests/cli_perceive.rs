//! `storey perceive` in building B: the lobby facing car A1's shut mirror door, the open car,
//! the docking station's outside marker, the door by storey's own segmentation network, and
//! bad input.

mod common;
use common::storey;

fn run(args: &[&str]) -> serde_json::Value {
    let out = storey(args);
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn perceive_the_lobby_the_open_car_and_the_dock() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    // 1.6 m in front of A1's shut door (a mirror bank): the door and the robot's reflection.
    let j = run(&["perceive", "--at", "1@5.4,8.6,-90", "--out", out, "--json"]);
    let e = &j["elevator"];
    let truth = &j["truth"]["door_centre"];
    let d = |p: &serde_json::Value| {
        (p[0].as_f64().unwrap() - truth[0].as_f64().unwrap()).hypot(p[1].as_f64().unwrap() - truth[1].as_f64().unwrap())
    };
    assert!(d(&e["p_elev"]) < 0.15, "{j}");
    assert!(d(&e["p_reflected_robot"]) < 0.3, "{j}");
    assert_eq!(e["accepted"], true);
    assert_eq!(j["drivable"]["boarded"], false);
    for f in ["camera-front.png", "camera-rear.png", "camera-left.png", "camera-right.png", "drivable.png"] {
        assert!(dir.path().join(f).is_file(), "{f}");
    }
    // The same by storey's own network's labels instead of the simulator's.
    let n = run(&["perceive", "--at", "1@5.4,8.6,-90", "--segmenter", "network", "--out", out, "--json"]);
    assert_eq!(n["segmenter"], "network");
    assert!(d(&n["elevator"]["p_elev"]) < 0.15, "{n}");
    assert_eq!(n["elevator"]["accepted"], true, "{n}");
    // The car brought down and held open: the boarding goal lies inside it.
    let j = run(&["perceive", "--at", "1@5.4,8.3,-90", "--car-open", "A1", "--out", out, "--json"]);
    let g = &j["elevator"]["boarding_goal"];
    let (gx, gy) = (g[0].as_f64().unwrap(), g[1].as_f64().unwrap());
    assert!((4.4..6.4).contains(&gx) && (4.8..7.0).contains(&gy), "goal {g} outside car A1: {j}");
    // The dock's outside marker from 1 m (the camera is 0.36 m ahead of the base).
    let j = run(&["perceive", "--at", "8@45.6,9.62,90", "--out", out, "--json"]);
    let m = j["markers"].as_array().unwrap().iter().find(|m| m["id"] == 0 && m["camera"] == "front").expect("marker 0");
    assert!((m["distance_m"].as_f64().unwrap() - 1.0).abs() < 0.05, "{m}");
    // Bad input: exit 1 naming what is wrong.
    for (args, says) in [
        (vec!["perceive", "--at", "1@5.4,8.6"], "FLOOR@X,Y,YAW_DEG"),
        (vec!["perceive", "--at", "5.4,8.6,0"], "FLOOR@X,Y,YAW_DEG"),
        (vec!["perceive", "--at", "99@5.4,8.6,0"], "99"),
        (vec!["perceive", "--at", "1@5.4,8.6,0", "--car-open", "Z9"], "Z9"),
        (vec!["perceive", "--sim", "/nonexistent.toml", "--at", "1@5.4,8.6,0"], "/nonexistent.toml"),
        (vec!["perceive", "--at", "1@5.4,8.6,0", "--segmenter", "/nowhere/seg.onnx"], "/nowhere/seg.onnx"),
        (vec!["perceive", "--at", "1@5.4,8.6,0", "--segmenter", "Cargo.toml"], "Cargo.toml"),
    ] {
        let mut a = args.clone();
        a.extend(["--out", out]);
        let o = storey(&a);
        assert_eq!(o.status.code(), Some(1), "{a:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(says), "{a:?}: {err}");
    }
}
