//! `storey tags` on a real photo of the AprilTag test set, and on bad input.

mod common;
use common::storey;

#[test]
fn tags_in_a_real_photo_and_bad_input() {
    let Some(photo) = storey_testdata::file("apriltag/apriltag_test", "34139872896_defdb2f8d9_c.jpg") else {
        return;
    };
    let p = photo.to_str().unwrap();
    let out = storey(&["tags", p, "--no-refine-edges", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let tags = j["tags"].as_array().unwrap();
    // The reference detector's ground truth: 10 tags, id 0, corners in its order.
    let gt = std::fs::read_to_string(photo.with_extension("txt")).unwrap();
    let truth: Vec<Vec<f64>> = gt
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.replace(['(', ')', ','], " ").split_whitespace().skip(1).map(|t| t.parse().unwrap()).collect())
        .collect();
    assert_eq!((tags.len(), truth.len()), (10, 10));
    for t in &truth {
        let hit = tags.iter().find(|d| {
            let c = d["corners"].as_array().unwrap();
            (0..4).all(|i| {
                let (x, y) = (c[i][0].as_f64().unwrap(), c[i][1].as_f64().unwrap());
                (x - t[2 * i]).hypot(y - t[2 * i + 1]) < 0.5
            })
        });
        assert!(hit.is_some_and(|d| d["id"] == 0), "no detection within 0.5 px of {t:?}");
    }
    assert_eq!((j["width"].as_u64(), j["height"].as_u64()), (Some(799), Some(533)));
    // With a camera, every tag has a pose in front of it.
    let out = storey(&["tags", p, "--size", "0.2", "--intrinsics", "700,700,400,266", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for t in j["tags"].as_array().unwrap() {
        assert!(t["pose"]["translation_m"][2].as_f64().unwrap() > 0.0, "{t}");
        assert!(t["pose"]["rms_px"].as_f64().unwrap() < 2.0, "{t}");
    }
    // Bad input: exit 1 with the reason.
    let txt = photo.with_extension("txt");
    for (args, says) in [
        (vec!["tags", "/nonexistent/photo.png"], "/nonexistent/photo.png"),
        (vec!["tags", txt.to_str().unwrap()], ".txt"),
        (vec!["tags", p, "--size", "0.1"], "--intrinsics"),
        (vec!["tags", p, "--size", "0.1", "--intrinsics", "1,2,x,4"], "--intrinsics"),
        (vec!["tags", p, "--size=-1", "--intrinsics", "600,600,400,266"], "tag size"),
        (vec!["tags", p, "--family", "tag25h9"], "tag36h11"),
        (vec!["tags", p, "--quad-decimate", "0"], "quad_decimate"),
    ] {
        let o = storey(&args);
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(says), "{args:?}: {err}");
    }
}
