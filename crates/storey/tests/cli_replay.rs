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
    assert_eq!((j["packets"].as_u64(), j["partial_frames"].as_u64()), (Some(192), Some(0)), "the capture's statistics");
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

/// `storey replay --map`: the localizer on a map of the recording's first frame (deskewed to
/// its sweep start at the platform's 2.49 m/s, README, as a survey's SLAM would store it).
/// The poses of the three frames' sweep starts are 0, then small_gicp's steps added up
/// (0.2285 m, then 0.4973 m along x): each within 3 cm, every frame accepted.
#[test]
fn localization_on_a_map_of_the_first_frame() {
    let Some(dir) = storey_testdata::dir("lidar-ouster") else { return };
    let (pcap, meta) = (dir.join("OS-1-128_v2.3.0_1024x10_lb_n3.pcap"), dir.join("OS-1-128_v2.3.0_1024x10.json"));
    let (pcap, meta) = (pcap.to_str().unwrap(), meta.to_str().unwrap());
    let tmp = tempfile::tempdir().unwrap();
    let map = common::first_frame_map(&dir, tmp.path());
    let m = map.to_str().unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec!["replay", "--lidar-pcap", pcap, "--metadata", meta, "--map", m, "--window-radius", "60"];
        args.extend_from_slice(extra);
        storey(&args)
    };
    let out = run(&["--json", "--at", "1.5,-1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let f = j["frames"].as_array().unwrap();
    assert_eq!(f.len(), 3);
    for (row, want) in f.iter().zip([[0.0, 0.0, 0.0], [0.2285, 0.0045, 0.0060], [0.4973, 0.0125, 0.0028]]) {
        let p = &row["pose"];
        let got = [p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap(), p["z"].as_f64().unwrap()];
        let err = ((got[0] - want[0]).powi(2) + (got[1] - want[1]).powi(2) + (got[2] - want[2]).powi(2)).sqrt();
        eprintln!("frame {}: {got:?}, {err:.4} m from the reference", row["frame_id"]);
        assert_eq!(row["accepted"], true, "{row}");
        assert!(err < 0.03, "frame {}: {got:?} vs {want:?}", row["frame_id"]);
        assert!(p["yaw"].as_f64().unwrap().abs() < 0.5f64.to_radians());
    }
    // Bad input: a clear exit 1 naming what is wrong.
    for (args, says) in [
        (vec!["--at", "one,two"], "--at"),
        (vec!["--floor", "9"], "floors with clouds"),
        (vec!["--at", "40,40", "--search-radius", "2"], "not found"),
    ] {
        let out = run(&args);
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(says),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
