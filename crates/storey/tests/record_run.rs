//! `--record` on a simulated run (a ride from floor 3 to floor 1 in building A): the MCAP
//! file opens in Foxglove's own reader (PyPI `mcap`, STOREY_MCAP_PYTHON) with every topic
//! the README lists and the layout in docs/ shows, each with its schema by name and the
//! message counts storey reports; what it holds matches what the harness measured.

use storey::harness::{Harness, HarnessOptions};
use storey_sim::{BuildingSpec, LidarModel, Sim};
use storey_task::RobotEvent;

mod common;

#[test]
fn a_recorded_ride_opens_in_foxglove_s_reader_with_the_layout_s_topics() {
    let Some(python) = storey_testdata::made("STOREY_MCAP_PYTHON", "a Python with PyPI's mcap") else { return };
    let map = common::surveyed("A");
    let mut sim = Sim::new(BuildingSpec::builtin("A").expect("built-in"));
    sim.people.clear();
    let options = HarnessOptions { lidar: LidarModel::os1_64(512), ..HarnessOptions::default() };
    let mut h = Harness::new(sim, map, options).expect("harness");
    h.start_at("305", 0.0).expect("start");
    let tmp = tempfile::tempdir().expect("dir");
    let file = tmp.path().join("ride.mcap");
    h.record_to(&file, storey_record::RecordOptions::default()).expect("record");
    let (cycles_before, transitions_before, sweeps_before) = (h.step_ms.len(), h.transitions.len(), h.sweeps);
    h.go_to("102").expect("102");
    let written = h.finish_recording().expect("finish").expect("a recording");
    assert_eq!(h.rides, 1);
    let cycles = (h.step_ms.len() - cycles_before) as u64;
    let n = |topic: &str| written.messages.get(topic).copied().unwrap_or(0);
    // Of the sweeps the robot took (it declines those it would not register).
    let sweeps = (h.sweeps - sweeps_before) as u64;
    assert!(sweeps < cycles, "{sweeps} sweeps in {cycles} cycles");
    assert_eq!(n("/lidar/points"), sweeps.div_ceil(5), "every 5th sweep by default");
    assert_eq!((n("/laser/front"), n("/laser/rear"), n("/localization")), (cycles, cycles, cycles));
    assert_eq!(n("/map"), 2, "floor 3's map, then floor 1's after the ride");
    let transitions =
        h.transitions[transitions_before..].iter().filter(|(_, e)| matches!(e, RobotEvent::Transition { .. })).count()
            as u64;
    assert!(n("/log") >= transitions && transitions > 5, "{} log lines, {transitions} transitions", n("/log"));
    assert!(n("/route") >= 1 && n("/graph") == 3, "{written:?}");
    let floors = 3;
    // Per step: truth, map → odom, odom → base_link; once: the floors and sensor mounts.
    assert!(n("/tf") >= 3 * cycles && n("/tf") <= 3 * cycles + floors + 3 + 4, "{}", n("/tf"));
    assert!(written.span_s > 30.0, "{} s", written.span_s);

    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scripts/check_mcap.py");
    let out = std::process::Command::new(&python).arg(script).arg(&file).output().expect("python");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    for (topic, count) in &written.messages {
        assert_eq!(j["messages"][topic], *count, "{topic}: {j}");
        assert_eq!(j["statistics"][topic], *count, "{topic}");
    }
    for (topic, schema) in [
        ("/tf", "foxglove.FrameTransform"),
        ("/lidar/points", "foxglove.PointCloud"),
        ("/map", "foxglove.PointCloud"),
        ("/laser/front", "foxglove.LaserScan"),
        ("/laser/rear", "foxglove.LaserScan"),
        ("/graph", "foxglove.SceneUpdate"),
        ("/route", "foxglove.SceneUpdate"),
        ("/log", "foxglove.Log"),
        ("/localization", "storey.Values"),
    ] {
        assert_eq!(j["channels"][topic]["schema"], schema, "{topic}");
    }
    // Every topic the layout in docs/ shows is in the recording.
    let layout: serde_json::Value =
        serde_json::from_str(include_str!("../../../docs/foxglove-layout.json")).expect("layout");
    let c = &layout["configById"];
    let mut shown: Vec<String> = c["3D!storey"]["topics"].as_object().expect("3D topics").keys().cloned().collect();
    shown.push(c["RosOut!log"]["topicToRender"].as_str().expect("log").to_string());
    for p in c["Plot!error"]["paths"].as_array().expect("paths") {
        shown.push(p["value"].as_str().expect("path").split('.').next().expect("topic").to_string());
    }
    for topic in shown {
        assert!(j["channels"].get(&topic).is_some(), "the layout shows {topic}, which is not recorded");
    }
}
