//! `storey map import-rmf / import-osm / check` on the real maps, and bad bundles.

mod common;
use common::storey;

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
    // Issue 17.8: a root never closed, and a file with nothing routable, were imported.
    for (name, text, says) in [
        ("cut.osm", "<osm><node id='1' lat='50' lon='7'/>", "never closed"),
        ("empty.osm", "<osm version='0.6'></osm>", "no routable nodes"),
    ] {
        let f = dir.path().join(name);
        std::fs::write(&f, text).unwrap();
        let r = storey(&["map", "import-osm", f.to_str().unwrap(), dir.path().join("x").to_str().unwrap()]);
        assert_eq!(r.status.code(), Some(1), "{name}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains(name) && err.contains(says), "{name}: {err}");
    }
}

/// `storey map build` on a bundle whose floors carry clouds made from a real scan moved by
/// known motions: the stored T_B_M are the motions (5 cm / 0.5°), building.pcd is written.
#[test]
fn map_build_stacks_the_floor_clouds() {
    let (Some(rmf), Some(scan)) = (
        storey_testdata::file("buildings/rmf", "hotel.building.yaml"),
        storey_testdata::file("lidar", "fast_gicp_251370668.pcd"),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("b");
    assert!(storey(&["map", "import-rmf", rmf.to_str().unwrap(), out.to_str().unwrap()]).status.success());
    let base = storey_cloud::remove_invalid(&storey_cloud::read(&scan).unwrap(), 0.0, f32::INFINITY).into_points();
    // (x, y, yaw deg) of each floor's frame in the building frame; heights from the map (0, 8, 16).
    let truth = [(0.0, 0.0, 0.0, 0.0), (0.3, -0.25, 5.0, 8.0), (-0.2, 0.3, -4.0, 16.0)];
    let mut manifest = std::fs::read_to_string(out.join("storey-map.toml")).unwrap();
    for (k, (x, y, yaw, z)) in truth.iter().enumerate() {
        let t = nalgebra::Isometry3::new(
            nalgebra::Vector3::new(*x, *y, *z),
            nalgebra::Vector3::new(0.0, 0.0, f64::to_radians(*yaw)),
        );
        let inv = t.inverse();
        let pts: Vec<[f32; 3]> = base
            .iter()
            .map(|p| {
                let q = inv * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64 + z);
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect();
        let name = format!("L{}", k + 1);
        storey_cloud::write(
            &out.join(format!("{name}.pcd")),
            &storey_cloud::PointCloud::from_points(pts),
            storey_cloud::Encoding::Binary,
        )
        .unwrap();
        manifest = manifest.replacen(
            &format!("name = \"{name}\""),
            &format!("name = \"{name}\"\ncloud = \"{name}.pcd\"\nshared = [[-15.0, -15.0, -3.0, 15.0, 15.0, 3.0]]"),
            1,
        );
    }
    std::fs::write(out.join("storey-map.toml"), &manifest).unwrap();
    let r = storey(&["map", "build", out.to_str().unwrap(), "--json"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let j: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    for (f, (x, y, yaw, z)) in j["floors"].as_array().unwrap().iter().zip(truth) {
        let m = &f["T_B_M"];
        let g = |r: usize, c: usize| m[r][c].as_f64().unwrap();
        let got_yaw = g(1, 0).atan2(g(0, 0)).to_degrees();
        let et = ((g(0, 3) - x).powi(2) + (g(1, 3) - y).powi(2) + (g(2, 3) - z).powi(2)).sqrt();
        assert!(et < 0.05 && (got_yaw - yaw).abs() < 0.5, "floor {}: {et} m, yaw {got_yaw} vs {yaw}", f["name"]);
        assert!(f["warning"].is_null(), "{}", f["warning"]);
    }
    assert!(out.join("building.pcd").is_file());
    assert!(storey(&["map", "check", out.to_str().unwrap()]).status.success(), "the bundle still loads");
    // Issue 17: a floor that does not register (its shared area moved where it has no
    // points) was written into the manifest with exit 0. Now exit 1 and nothing written,
    // unless --allow-failed-floors, which writes it flagged.
    let path = out.join("storey-map.toml");
    let good = std::fs::read_to_string(&path).unwrap();
    let area = "[-15.0, -15.0, -3.0, 15.0, 15.0, 3.0]";
    let last = manifest.rfind(area).expect("L3's shared area");
    let broken =
        format!("{}[500.0, 500.0, -3.0, 501.0, 501.0, 3.0]{}", &manifest[..last], &manifest[last + area.len()..]);
    std::fs::write(&path, &broken).unwrap();
    let r = storey(&["map", "build", out.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(1));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("floor L3") && err.contains("nothing written"), "{err}");
    assert_eq!(std::fs::read_to_string(&path).unwrap(), broken, "the manifest was rewritten");
    let r = storey(&["map", "build", out.to_str().unwrap(), "--allow-failed-floors"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let written = std::fs::read_to_string(&path).unwrap();
    assert_eq!(written.matches("stack_warning").count(), 1, "{written}");
    std::fs::write(&path, &good).unwrap();
    // Issue 17: stacking settings from a file (`--options`). A threshold no real fitness
    // meets fails floors L2 and L3; a field out of range or unknown is an error naming it.
    let opts = dir.path().join("stack.toml");
    let build_with = |text: &str| {
        std::fs::write(&opts, text).unwrap();
        storey(&["map", "build", out.to_str().unwrap(), "--options", opts.to_str().unwrap()])
    };
    let r = build_with("score_threshold = 1e-9\n[ndt.optimizer]\nmax_iterations = 50\n");
    assert_eq!(r.status.code(), Some(1), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(String::from_utf8_lossy(&r.stderr).contains("floor L2"), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(std::fs::read_to_string(&path).unwrap(), good, "nothing written");
    let r = build_with("[ndt_map]\nresolution_m = 1.0\ncoarse_layers = 3\n");
    assert!(r.status.success(), "the defaults spelled out: {}", String::from_utf8_lossy(&r.stderr));
    for (text, says) in [
        ("score_threshold = -1.0\n", "score_threshold = -1"),
        ("[ndt]\noutlier_ratio = 2.0\n", "ndt.outlier_ratio"),
        ("scor_threshold = 0.2\n", "scor_threshold"),
        ("[ndt.optimizer]\nmethod = \"newton\"\n", "newton"),
    ] {
        let r = build_with(text);
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success() && err.contains("stack.toml") && err.contains(says), "{text}: {err}");
    }
    std::fs::write(&path, good).unwrap();
    let png = dir.path().join("png");
    let r = storey(&["map", "render", out.to_str().unwrap(), "--out", png.to_str().unwrap()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    for f in ["floor_L1.png", "floor_L2.png", "floor_L3.png", "side.png"] {
        let bytes = std::fs::read(png.join(f)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{f} is a PNG");
        // Width and height from the IHDR chunk: a real picture, not a 1x1 stub.
        let (w, h) = (
            u32::from_be_bytes(bytes[16..20].try_into().unwrap()),
            u32::from_be_bytes(bytes[20..24].try_into().unwrap()),
        );
        assert!(w > 100 && h > 50, "{f}: {w} x {h}");
    }
    let svg = std::fs::read_to_string(png.join("floor_L1.svg")).unwrap();
    assert!(svg.contains(">lobby</text>") && svg.contains(">Lift1</text>"), "named nodes and banks are labelled");
}
