//! `storey replay` on the real OS1-128 recording: NDT odometry steps against small_gicp's
//! GICP estimates in shared/data/lidar-ouster/README.md (0.229 m and 0.269 m; the README
//! says a single step may disagree by 2-3 cm).

mod common;
use common::storey;

#[test]
fn odometry_steps_agree_with_the_reference() {
    let Some(dir) = storey_testdata::dir("lidar-ouster") else { return };
    let (pcap, meta) = (dir.join("OS-1-128_v2.3.0_1024x10_lb_n3.pcap"), dir.join("OS-1-128_v2.3.0_1024x10.json"));
    let out =
        storey(&["replay", "--json", "--lidar-pcap", pcap.to_str().unwrap(), "--metadata", meta.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let frames = j["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    assert!(frames[0]["step"].is_null());
    // small_gicp GICP, T_target_source of frame i+1 onto frame i (README table).
    let reference = [([0.2285, 0.0045, 0.0060], 0.23), ([0.2688, 0.0080, -0.0032], 0.12)];
    for (f, (t, rot)) in frames[1..].iter().zip(reference) {
        let s = &f["step"];
        let d = [s["dx"].as_f64().unwrap(), s["dy"].as_f64().unwrap(), s["dz"].as_f64().unwrap()];
        let err = ((d[0] - t[0]).powi(2) + (d[1] - t[1]).powi(2) + (d[2] - t[2]).powi(2)).sqrt();
        assert!(err < 0.03, "frame {}: step {d:?} vs {t:?} ({err:.4} m)", f["frame_id"]);
        assert!((s["rot_deg"].as_f64().unwrap() - rot).abs() < 0.3, "frame {}", f["frame_id"]);
        assert_eq!(s["converged"], true);
    }
}
