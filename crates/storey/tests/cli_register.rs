//! `storey register` on the real scan pair: the transform against the reference, the JSON
//! shape, and bad input.

mod common;
use common::storey;

#[test]
fn register_json_matches_the_reference_transform() {
    let (Some(src), Some(tgt)) = (
        storey_testdata::file("lidar", "fast_gicp_251371071.pcd"),
        storey_testdata::file("lidar", "fast_gicp_251370668.pcd"),
    ) else {
        return;
    };
    // small_gicp_T_target_source.txt, translation column.
    let gt = [0.488882, 0.121214, -0.0253342];
    for method in ["gicp", "vgicp", "ndt"] {
        let out = storey(&[
            "register",
            src.to_str().unwrap(),
            tgt.to_str().unwrap(),
            "--method",
            method,
            "--repeat",
            "2",
            "--json",
        ]);
        assert!(out.status.success(), "{method}: {}", String::from_utf8_lossy(&out.stderr));
        let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(j["converged"], true, "{method}");
        for (i, want) in gt.iter().enumerate() {
            let got = j["transform"][i][3].as_f64().unwrap();
            assert!((got - want).abs() < 0.05, "{method}: t[{i}] = {got}, reference {want}");
        }
        assert_eq!(j["transform"][3][3], 1.0);
        // Issue 17: NDT's defaults are the README's recommendation, a coarser source on a
        // finer target.
        let leaves = (j["voxel_m"].as_f64().unwrap(), j["target_voxel_m"].as_f64().unwrap());
        assert_eq!(leaves, if method == "ndt" { (0.5, 0.25) } else { (0.25, 0.25) }, "{method}");
        for stage in ["load", "filter", "downsample", "prepare", "align", "total"] {
            let t = &j["times_ms"][stage];
            assert!(t["median"].as_f64().unwrap() >= t["min"].as_f64().unwrap(), "{method} {stage}");
        }
    }
}

#[test]
fn register_bad_input() {
    let Some(src) = storey_testdata::file("lidar", "fast_gicp_251371071.pcd") else { return };
    let s = src.to_str().unwrap();
    assert_eq!(storey(&["register", s, s, "--guess", "1,2,3"]).status.code(), Some(1));
    assert_eq!(storey(&["register", s, s, "--guess", "a,0,0,0,0,0"]).status.code(), Some(1));
    assert_eq!(storey(&["register", s, "/no/such.pcd"]).status.code(), Some(1));
    assert_eq!(storey(&["register", s, s, "--method", "icp"]).status.code(), Some(2));
    let r = storey(&["register", s, s, "--resolution", "0"]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("resolution"));
    assert!(storey(&["register", s, s, "--guess", "-0.1,0,0,0,0,0.02"]).status.success());
}
