//! `storey sim`, `storey localize` and `storey demo` from the outside: JSON shapes, exit
//! codes and messages on bad input.

mod common;
use common::storey;

#[test]
fn sim_survey_writes_a_bundle_map_build_stacks_and_map_check_accepts() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("a");
    let o = storey(&["sim", "survey", "--building", "A", "--out", out.to_str().expect("utf-8"), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    let floors = v["floors"].as_array().expect("floors");
    assert_eq!(floors.len(), 3);
    assert!(floors.iter().all(|f| f["map_points"].as_u64().is_some_and(|n| n > 50_000)));
    for f in ["graph.osm", "storey-map.toml", "truth.json", "floor_1.pcd", "floor_2.pcd", "floor_3.pcd"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let b = storey(&["map", "build", out.to_str().expect("utf-8"), "--json"]);
    assert!(b.status.success(), "{}", String::from_utf8_lossy(&b.stderr));
    let v: serde_json::Value = serde_json::from_slice(&b.stdout).expect("json");
    for f in v["floors"].as_array().expect("floors") {
        assert!(f["warning"].is_null(), "{f}");
        assert!(f["T_B_M"].as_array().is_some_and(|r| r.len() == 4));
    }
    let c = storey(&["map", "check", out.to_str().expect("utf-8")]);
    assert!(c.status.success(), "{}", String::from_utf8_lossy(&c.stderr));
}

#[test]
fn bad_buildings_and_options_are_clear_errors() {
    let dir = tempfile::tempdir().expect("temp dir");
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\nfloors = []\nlayouts = []\n").expect("write");
    let o = storey(&["sim", "survey", "--building", bad.to_str().expect("utf-8"), "--out", "/nonexistent/x"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.toml") && err.contains("floors"), "{err}");
    let o = storey(&["sim", "info", "--building", "nope"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains("nope: neither a built-in building (B, A) nor a building spec file")
    );
    let o = storey(&["sim", "survey", "--building", "A", "--out", "x", "--columns", "700"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("512, 1024 or 2048"));
    let o = storey(&["sim", "info", "--building", "A", "--json"]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(v["floors"][1]["rooms"][0], "201");
    let o = storey(&["localize", "--map", dir.path().to_str().expect("utf-8"), "--from", "101", "--to", "107"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("storey-map.toml"), "{}", String::from_utf8_lossy(&o.stderr));
    // A robot configuration with a bad value: the field named, before anything is surveyed.
    let robot = dir.path().join("robot.toml");
    std::fs::write(&robot, "[base]\nv_max_mps = -1.0\n").expect("write");
    let o = storey(&["demo", "--robot", robot.to_str().expect("utf-8"), "--data", dir.path().to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("base.v_max_mps") && !dir.path().join("building-B").exists(), "{err}");
    // A segmentation network file that is not there: named, before anything is surveyed.
    std::fs::write(&robot, "[elevator]\naim = \"camera\"\nsegmenter = { model = \"seg.onnx\" }\n").expect("write");
    let o = storey(&["demo", "--robot", robot.to_str().expect("utf-8"), "--data", dir.path().to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("elevator.segmenter.model") && err.contains("seg.onnx"), "{err}");
    assert!(!dir.path().join("building-B").exists(), "{err}");
    let o = storey(&["demo", "--day", "16", "--data", dir.path().to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--day must be 1-15"));
}

/// `storey ... | head`: the reader closes the pipe before storey writes. That ends the
/// output quietly with exit 0, as in ripgrep, not a "failed printing to stdout" panic.
#[test]
fn a_closed_pipe_ends_the_output_without_a_panic() {
    for args in [&["sim", "info", "--building", "B"][..], &["sim", "info", "--building", "B", "--json"][..]] {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_storey"))
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("spawn storey");
        // Building B takes milliseconds to build, so the pipe is closed before the first write.
        drop(child.stdout.take());
        let o = child.wait_with_output().expect("wait");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert_eq!(o.status.code(), Some(0), "{args:?}: {err}");
    }
}
