//! `storey cloud from-pcap` on the real OS1-128 recording: the frames it writes hold the
//! points of the vendor SDK's PCDs.

mod common;
use common::storey;

#[test]
fn from_pcap_writes_the_sdk_frames() {
    let Some(dir) = storey_testdata::dir("lidar-ouster") else { return };
    let out = tempfile::tempdir().unwrap();
    let (pcap, meta) = (dir.join("OS-1-128_v2.3.0_1024x10_lb_n3.pcap"), dir.join("OS-1-128_v2.3.0_1024x10.json"));
    let (pcap, meta, o) = (pcap.to_str().unwrap(), meta.to_str().unwrap(), out.path().to_str().unwrap());
    let r = storey(&["cloud", "from-pcap", pcap, "--metadata", meta, "--out", o, "--json"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let j: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let frames = j["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    for f in frames {
        let id = f["frame_id"].as_u64().unwrap();
        let ours = storey_cloud::read(f["file"].as_str().unwrap().as_ref()).unwrap();
        let sdk = storey_cloud::read(&dir.join(format!("os1-128_{id:06}.pcd"))).unwrap();
        assert_eq!(f["points"].as_u64().unwrap() as usize, sdk.len());
        assert!(ours.points() == sdk.points(), "frame {id}: points differ");
        assert!(ours.field("ring") == sdk.field("ring"), "frame {id}: rings differ");
        assert!(ours.field("intensity") == sdk.field("intensity"), "frame {id}: intensities differ");
        let (a, b) = (ours.field_f32("t").unwrap(), sdk.field_f32("t").unwrap());
        let worst = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
        assert!(worst < 1e-7, "frame {id}: t differs by {worst} s");
    }
    let readme = dir.join("README.md");
    let bad = storey(&["cloud", "from-pcap", readme.to_str().unwrap(), "--metadata", meta, "--out", o]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not a pcap"));
}
