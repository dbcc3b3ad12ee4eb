//! `storey cloud …` as a user runs it: outputs checked against the library on real files,
//! exit codes 0 / 1 (bad input) / 2 (bad usage), and no partial outputs.

use std::path::Path;
use std::process::Output;

mod common;
use common::storey;

fn json(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("one JSON object on stdout")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn info_json_reports_the_real_scan() {
    let Some(file) = storey_testdata::file("lidar", "fast_gicp_251370668.pcd") else { return };
    let j = json(&storey(&["cloud", "info", s(&file), "--json"]));
    assert_eq!(j["points"], 69_088);
    assert_eq!(j["invalid"], 5_032);
    assert_eq!(j["width"], 69_088);
    assert_eq!(j["height"], 1);
    assert_eq!(j["fields"][0]["name"], "intensity");
    let cloud = storey_cloud::read(&file).unwrap();
    let (lo, hi) = cloud.bounds().unwrap();
    for a in 0..3 {
        assert_eq!(j["bounds"]["min"][a].as_f64().unwrap() as f32, lo[a]);
        assert_eq!(j["bounds"]["max"][a].as_f64().unwrap() as f32, hi[a]);
    }
    let Some(org) = storey_testdata::file("pcd_format", "pypcd4_binary_compressed_organized.pcd") else { return };
    let j = json(&storey(&["cloud", "info", s(&org), "--json"]));
    assert_eq!((j["width"].as_u64(), j["height"].as_u64(), j["organized"].as_bool()), (Some(4), Some(2), Some(true)));
    assert_eq!(j["invalid"], 1, "the cube corner at the origin");
}

#[test]
fn convert_and_downsample_agree_with_the_library() {
    let Some(file) = storey_testdata::file("lidar", "small_gicp_source.ply") else { return };
    let dir = tempfile::tempdir().unwrap();
    let original = storey_cloud::read(&file).unwrap();
    for (name, flag) in
        [("a.pcd", "--compressed"), ("b.pcd", "--ascii"), ("c.ply", "--big-endian"), ("d.ply", "--binary")]
    {
        let out = dir.path().join(name);
        let r = storey(&["cloud", "convert", s(&file), s(&out), flag]);
        assert!(r.status.success(), "{name}: {}", String::from_utf8_lossy(&r.stderr));
        assert_eq!(storey_cloud::read(&out).unwrap().points(), original.points(), "{name}");
    }
    let out = dir.path().join("down.pcd");
    let j = json(&storey(&["cloud", "downsample", s(&file), s(&out), "--voxel", "0.25", "--json"]));
    let valid = storey_cloud::remove_invalid(&original, 0.0, f32::INFINITY);
    let expect = storey_cloud::voxel_downsample(valid.points(), 0.25).unwrap();
    assert_eq!(j["invalid_dropped"], 5_107);
    assert_eq!(j["output_points"], expect.len());
    assert_eq!(storey_cloud::read(&out).unwrap().points(), &expect[..]);
}

#[test]
fn bad_input_exits_1_and_bad_usage_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.pcd");
    let r = storey(&["cloud", "info", s(&missing)]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("missing.pcd"));

    let broken = dir.path().join("broken.pcd");
    std::fs::write(&broken, "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 10\nDATA binary\n\0\0\0\0")
        .unwrap();
    let out = dir.path().join("out.ply");
    let r = storey(&["cloud", "convert", s(&broken), s(&out)]);
    assert_eq!(r.status.code(), Some(1));
    let msg = String::from_utf8_lossy(&r.stderr);
    assert!(msg.contains("broken.pcd") && msg.contains("truncated"), "{msg}");
    assert!(!out.exists(), "no output on failure");

    let Some(file) = storey_testdata::file("pcd_format", "pypcd4_ascii.pcd") else { return };
    let r = storey(&["cloud", "convert", s(&file), s(&out), "--compressed"]);
    assert_eq!(r.status.code(), Some(1), "PLY has no compressed encoding");
    assert!(!out.exists());
    let r = storey(&["cloud", "downsample", s(&file), s(&out), "--voxel=-1"]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("leaf"));
    assert_eq!(storey(&["cloud", "convert", s(&file), s(&out), "--ascii", "--compressed"]).status.code(), Some(2));
    assert_eq!(storey(&["cloud", "info"]).status.code(), Some(2));
    assert_eq!(storey(&["cloud", "frobnicate"]).status.code(), Some(2));
    assert_eq!(storey(&["--threads", "0", "cloud", "info", s(&file)]).status.code(), Some(2));
}
