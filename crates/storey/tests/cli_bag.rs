//! `storey replay --bag`: ROS 2 bags written by a third party (`rosbags`, PyPI, in the venv
//! `.ci/run` makes: `scripts/ouster_bags.py` into STOREY_BAGS) of the same three real Ouster
//! frames that `storey replay --lidar-pcap` decodes, in both rosbag2 storages and both field
//! layouts, give the pcap replay's poses within 1 mm; `--record` files read back with
//! Foxglove's own reader (PyPI `mcap`, STOREY_MCAP_PYTHON).

mod common;
use common::storey;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn setup() -> Option<(PathBuf, PathBuf)> {
    let data = storey_testdata::dir("lidar-ouster")?;
    let bags = storey_testdata::made("STOREY_BAGS", "scripts/ouster_bags.py writes the bags")?;
    Some((data, bags))
}

fn run(args: &[&str]) -> Value {
    let out = storey(args);
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("json")
}

fn pcap_args(data: &Path) -> Vec<String> {
    let pcap = data.join("OS-1-128_v2.3.0_1024x10_lb_n3.pcap");
    let meta = data.join("OS-1-128_v2.3.0_1024x10.json");
    ["replay", "--json", "--lidar-pcap", pcap.to_str().unwrap(), "--metadata", meta.to_str().unwrap()]
        .map(String::from)
        .to_vec()
}

fn poses(j: &Value) -> Vec<[f64; 4]> {
    j["frames"]
        .as_array()
        .expect("frames")
        .iter()
        .map(|f| {
            let p = &f["pose"];
            ["x", "y", "z", "yaw"].map(|k| p[k].as_f64().expect("pose"))
        })
        .collect()
}

/// Largest position difference (m) and yaw difference (rad) between two runs' poses.
fn worst(a: &[[f64; 4]], b: &[[f64; 4]]) -> (f64, f64) {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).fold((0.0, 0.0), |(d, y), (p, q)| {
        let dp = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        (f64::max(d, dp), f64::max(y, (p[3] - q[3]).abs()))
    })
}

#[test]
fn every_bag_replays_to_the_poses_of_the_pcap() {
    let Some((data, bags)) = setup() else { return };
    let pcap: Vec<String> = pcap_args(&data);
    let want = poses(&run(&pcap.iter().map(String::as_str).collect::<Vec<_>>()));
    assert_eq!(want.len(), 3);
    for name in ["mcap_ouster", "sqlite3_ouster", "mcap_float64", "sqlite3_float64"] {
        let bag = bags.join(name);
        let j = run(&["replay", "--json", "--bag", bag.to_str().unwrap(), "--points", "/ouster/points"]);
        let (d, yaw) = worst(&poses(&j), &want);
        eprintln!("{name}: {d:.6} m, {:.5} deg from the pcap replay", yaw.to_degrees());
        assert!(d < 1e-3 && yaw < 1e-3f64.to_radians() * 60.0, "{name}: {d} m, {yaw} rad");
        assert_eq!(j["storage"], if name.starts_with("mcap") { "mcap" } else { "sqlite3" });
    }
}

/// On the map of the first frame, the localizer (which deskews each sweep by its per-point
/// times) gives the same poses from a bag as from the pcap: the `t` field (uint32 ns since
/// the stamp, or float64 absolute seconds) decodes to the driver's per-point times.
#[test]
fn a_bag_localizes_on_a_map_like_the_pcap() {
    let Some((data, bags)) = setup() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let map = common::first_frame_map(&data, tmp.path());
    let on_map = ["--map", map.to_str().unwrap(), "--window-radius", "60", "--at", "1.5,-1"];
    let mut pcap: Vec<String> = pcap_args(&data);
    pcap.extend(on_map.map(String::from));
    let want = poses(&run(&pcap.iter().map(String::as_str).collect::<Vec<_>>()));
    for name in ["mcap_ouster", "sqlite3_float64"] {
        let bag = bags.join(name);
        let mut args = vec!["replay", "--json", "--bag", bag.to_str().unwrap(), "--points", "/ouster/points"];
        args.extend(on_map);
        let j = run(&args);
        assert!(j["frames"].as_array().unwrap().iter().all(|f| f["accepted"] == true), "{name}: {j}");
        let (d, yaw) = worst(&poses(&j), &want);
        eprintln!("{name} on the map: {d:.6} m, {:.5} deg from the pcap replay", yaw.to_degrees());
        assert!(d < 1e-3 && yaw < 0.06f64.to_radians(), "{name}: {d} m, {yaw} rad");
    }
}

/// `--odom` seeds each registration with the bag's odometry (the reference poses) and
/// `--imu` gives the sweep's yaw rate: NDT still lands where the pcap replay does.
#[test]
fn odometry_and_imu_topics_seed_the_registration() {
    let Some((data, bags)) = setup() else { return };
    let pcap: Vec<String> = pcap_args(&data);
    let want = poses(&run(&pcap.iter().map(String::as_str).collect::<Vec<_>>()));
    let bag = bags.join("sqlite3_ouster");
    let base = ["replay", "--json", "--bag", bag.to_str().unwrap(), "--points", "/ouster/points"];
    let mut args = base.to_vec();
    args.extend(["--odom", "/odom", "--imu", "/ouster/imu"]);
    let j = run(&args);
    let seeds: Vec<&str> = j["frames"].as_array().unwrap().iter().map(|f| f["seed"].as_str().unwrap()).collect();
    assert_eq!(seeds, ["motion model", "odometry", "odometry"]);
    let (d, _) = worst(&poses(&j), &want);
    assert!(d < 5e-3, "{d} m");
    let plain = run(&base);
    assert!(plain["frames"].as_array().unwrap().iter().all(|f| f["seed"] == "motion model"));
}

#[test]
fn bad_bags_and_bad_topics_exit_1_with_what_is_wrong() {
    let Some((_, bags)) = setup() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let cut = tmp.path().join("cut.mcap");
    let bytes = std::fs::read(bags.join("mcap_float64/mcap_float64.mcap")).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let ouster = bags.join("mcap_ouster");
    let (ouster, nox, cut) = (ouster.to_str().unwrap(), bags.join("mcap_nox"), cut.to_str().unwrap());
    for (args, says) in [
        (vec!["--bag", ouster, "--points", "/odom"], "topic /odom: is nav_msgs/msg/Odometry"),
        (vec!["--bag", ouster, "--points", "/velodyne_points"], "its topics: /odom, /ouster/imu, /ouster/points"),
        (vec!["--bag", ouster, "--points", "/ouster/points", "--imu", "/odom"], "topic /odom: is nav_msgs"),
        (vec!["--bag", nox.to_str().unwrap(), "--points", "/ouster/points"], "message 0: no x field"),
        (vec!["--bag", cut, "--points", "/ouster/points"], "cut.mcap: MCAP"),
    ] {
        let mut all = vec!["replay"];
        all.extend(args.iter());
        let out = storey(&all);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
    // Usage errors (clap, exit 2): a bag without its points topic, both sources.
    let out = storey(&["replay", "--bag", ouster]);
    assert_eq!(out.status.code(), Some(2));
    let out = storey(&["replay", "--bag", ouster, "--points", "/p", "--lidar-pcap", "x.pcap", "--metadata", "m.json"]);
    assert_eq!(out.status.code(), Some(2));
}

/// `--record`: Foxglove's reader opens the file, finds every topic with its schema by name
/// and the counts storey reports, decodes the first sweep's points as storey decoded them;
/// the file cut off part way still reads up to its last complete chunk.
#[test]
fn recordings_open_in_foxglove_s_reader() {
    let Some((_, bags)) = setup() else { return };
    let Some(python) = storey_testdata::made("STOREY_MCAP_PYTHON", "a Python with PyPI's mcap") else { return };
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("run.mcap");
    let bag = bags.join("mcap_ouster");
    let out = storey(&[
        "replay",
        "--bag",
        bag.to_str().unwrap(),
        "--points",
        "/ouster/points",
        "--record",
        file.to_str().unwrap(),
        "--record-decimation",
        "1",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(said.contains("recorded 12 messages on 4 topics"), "{said}");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scripts/check_mcap.py");
    let check = |extra: &[&str]| -> Value {
        let out = std::process::Command::new(&python).arg(script).arg(&file).args(extra).output().expect("python");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).expect("json")
    };
    let j = check(&[]);
    for (topic, schema) in [
        ("/lidar/points", "foxglove.PointCloud"),
        ("/tf", "foxglove.FrameTransform"),
        ("/log", "foxglove.Log"),
        ("/pose", "storey.Values"),
    ] {
        assert_eq!(j["channels"][topic]["schema"], schema, "{j}");
        assert_eq!(j["channels"][topic]["schema_encoding"], "jsonschema");
        assert_eq!(j["messages"][topic], 3, "{topic}: {j}");
        assert_eq!(j["statistics"][topic], 3, "{topic}: {j}");
    }
    let first =
        storey_record::Bag::open(&bag).unwrap().messages("/ouster/points", storey_record::POINT_CLOUD2).unwrap();
    let cloud = storey_record::cdr::point_cloud2(&first[0].data).unwrap().cloud;
    for (k, p) in j["first_points"].as_array().unwrap().iter().enumerate() {
        let got: Vec<f32> = p.as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
        assert_eq!(got, cloud.points()[k], "point {k}");
    }
    // Cut off at 60 %: the complete chunks read, the rest is reported as the end.
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let j = check(&["--stream"]);
    let read = j["messages"]["/lidar/points"].as_u64().unwrap_or(0);
    assert!((1..3).contains(&read), "{j}");
    assert!(j["error"].is_string(), "{j}");
}
