//! The three real Ouster frames as ROS 2 bags written by a third party (`rosbags`, PyPI:
//! `scripts/ouster_bags.py`, run by `.ci/run` into STOREY_BAGS), in both storages and both
//! field layouts: every bag decodes to the very points ouster-sdk decoded (the PCDs of
//! shared/data/lidar-ouster), with their per-point times.

use std::path::PathBuf;
use storey_record::{Bag, POINT_CLOUD2, StorageId, cdr};

fn setup() -> Option<(PathBuf, PathBuf)> {
    let data = storey_testdata::dir("lidar-ouster")?;
    let bags = storey_testdata::made("STOREY_BAGS", "scripts/ouster_bags.py writes the bags")?;
    Some((data, bags))
}

#[test]
fn every_bag_holds_the_frames_ouster_sdk_decoded() {
    let Some((data, bags)) = setup() else { return };
    let frames: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("frames.json")).unwrap()).unwrap();
    let frames = frames["frames"].as_array().unwrap();
    for (name, storage) in [
        ("mcap_ouster", StorageId::Mcap),
        ("sqlite3_ouster", StorageId::Sqlite3),
        ("mcap_float64", StorageId::Mcap),
        ("sqlite3_float64", StorageId::Sqlite3),
    ] {
        let bag = Bag::open(&bags.join(name)).unwrap();
        assert_eq!(bag.storage(), storage, "{name}");
        let topics: Vec<(&str, &str, usize)> =
            bag.topics().iter().map(|t| (t.name.as_str(), t.type_name.as_str(), t.count)).collect();
        assert_eq!(
            topics,
            [
                ("/odom", storey_record::ODOMETRY, 3),
                ("/ouster/imu", storey_record::IMU, 2),
                ("/ouster/points", POINT_CLOUD2, 3)
            ],
            "{name}"
        );
        let messages = bag.messages("/ouster/points", POINT_CLOUD2).unwrap();
        for (m, f) in messages.iter().zip(frames) {
            let c = cdr::point_cloud2(&m.data).unwrap();
            let pcd = storey_cloud::read(&data.join(f["file"].as_str().unwrap())).unwrap();
            let stamp = f["frame_timestamp_ns"].as_u64().unwrap() as f64 * 1e-9;
            assert!((c.stamp - stamp).abs() < 1e-9, "{name}: stamp {} vs {stamp}", c.stamp);
            assert_eq!(c.cloud.points(), pcd.points(), "{name}: the points, bit for bit");
            let (t, want) = (c.cloud.field_f32("t").unwrap(), pcd.field_f32("t").unwrap());
            let worst = t.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(worst < 1e-6, "{name}: per-point time off by up to {worst} s");
            assert_eq!(c.cloud.field_f32("intensity"), pcd.field_f32("intensity"), "{name}");
        }
        // The second frame's odometry is the reference pose's 0.245 m step along x.
        let odom = bag.messages("/odom", storey_record::ODOMETRY).unwrap();
        let o = cdr::odometry(&odom[1].data).unwrap();
        assert!((o.pose.translation.x - 0.2454).abs() < 1e-4, "{name}: {}", o.pose.translation.x);
    }
}

#[test]
fn bad_bags_are_errors_that_name_what_is_wrong() {
    let Some((_, bags)) = setup() else { return };
    let tmp = tempfile::tempdir().unwrap();
    // An unknown storage id.
    let dir = tmp.path().join("other");
    std::fs::create_dir(&dir).unwrap();
    let meta = std::fs::read_to_string(bags.join("mcap_ouster/metadata.yaml")).unwrap();
    std::fs::write(
        dir.join("metadata.yaml"),
        meta.replace("storage_identifier: mcap", "storage_identifier: rosbag_v1"),
    )
    .unwrap();
    let e = Bag::open(&dir).err().expect("unknown storage").to_string();
    assert!(e.contains("storage_identifier 'rosbag_v1'"), "{e}");
    // A truncated MCAP file.
    let bytes = std::fs::read(bags.join("mcap_ouster/mcap_ouster.mcap")).unwrap();
    let cut = tmp.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let e = Bag::open(&cut).err().expect("truncated").to_string();
    assert!(e.contains("cut.mcap: MCAP") && e.contains("complete messages"), "{e}");
    // A topic of another type, a topic not there, a cloud without x.
    let bag = Bag::open(&bags.join("mcap_ouster")).unwrap();
    let e = bag.messages("/odom", POINT_CLOUD2).unwrap_err().to_string();
    assert!(e.contains("/odom") && e.contains("nav_msgs/msg/Odometry"), "{e}");
    let e = bag.messages("/points", POINT_CLOUD2).unwrap_err().to_string();
    assert!(e.contains("/ouster/points"), "lists the topics: {e}");
    let bag = Bag::open(&bags.join("mcap_nox")).unwrap();
    let m = &bag.messages("/ouster/points", POINT_CLOUD2).unwrap()[0];
    let e = cdr::point_cloud2(&m.data).unwrap_err();
    assert!(e.contains("no x field") && e.contains("x_renamed"), "{e}");
    // Neither storage.
    let e = Bag::open(&data_file(tmp.path())).err().expect("not a bag").to_string();
    assert!(e.contains("neither an MCAP file nor an SQLite database"), "{e}");
}

fn data_file(dir: &std::path::Path) -> PathBuf {
    let p = dir.join("notes.mcap");
    std::fs::write(&p, "not a bag").unwrap();
    p
}
