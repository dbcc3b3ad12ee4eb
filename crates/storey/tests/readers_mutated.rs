//! Every reader of storey fed real files from `../shared/data`, cut short at 40 places and
//! with bytes overwritten at seeded random places (200 variants each): an error or a
//! value, never a panic (issue 17; the fuzz targets in `fuzz/` do this for hours, this is
//! the part `cargo test` runs). What a reader accepts is checked to be sane.

use std::path::PathBuf;

/// The variants of `bytes`: prefixes at 40 lengths, then 200 copies with 1-8 bytes set to
/// seeded values (some to the digits and delimiters text formats live on).
fn variants(bytes: &[u8]) -> Vec<Vec<u8>> {
    let mut out: Vec<Vec<u8>> = (0..40).map(|i| bytes[..bytes.len() * i / 40].to_vec()).collect();
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    const BYTES: &[u8] = b"0123456789-.e ,\n[]{}<>\"'=/:\x00\xff";
    for _ in 0..200 {
        let mut v = bytes.to_vec();
        if v.is_empty() {
            break;
        }
        for _ in 0..(next() % 8 + 1) {
            let at = (next() % v.len() as u64) as usize;
            v[at] = if next() % 2 == 0 { BYTES[(next() % BYTES.len() as u64) as usize] } else { next() as u8 };
        }
        out.push(v);
    }
    out
}

fn data(dir: &str, file: &str) -> Option<Vec<u8>> {
    storey_testdata::file(dir, file).map(|p: PathBuf| std::fs::read(p).expect("read"))
}

fn text(v: &[u8]) -> Option<&str> {
    std::str::from_utf8(v).ok()
}

#[test]
fn point_cloud_readers_survive_cut_and_mutated_real_files() {
    let files = [
        ("pcd_format", "pypcd4_ascii.pcd"),
        ("pcd_format", "pypcd4_ascii_multi_count.pcd"),
        ("pcd_format", "pypcd4_binary.pcd"),
        ("pcd_format", "pypcd4_binary_compressed.pcd"),
        ("pcd_format", "pypcd4_binary_compressed_organized.pcd"),
    ];
    for (dir, file) in files {
        let Some(bytes) = data(dir, file) else { return };
        for v in variants(&bytes) {
            if let Ok(c) = storey_cloud::read_pcd(&v, file) {
                assert!(c.len() * 3 <= v.len(), "{file}: {} points from {} bytes", c.len(), v.len());
            }
        }
    }
    let Some(ply) = data("lidar", "small_gicp_source.ply") else { return };
    // The head of the real scan: its header and the first vertices.
    let head = &ply[..ply.len().min(64 * 1024)];
    for v in variants(head) {
        if let Ok(c) = storey_cloud::read_ply(&v, "small_gicp_source.ply") {
            assert!(c.len() * 3 <= v.len());
        }
    }
}

#[test]
fn map_readers_survive_cut_and_mutated_real_files() {
    let Some(osm) = data("buildings/osm", "ropod_brsu.osm") else { return };
    let head = &osm[..osm.len().min(32 * 1024)];
    for v in variants(head) {
        if let Some(t) = text(&v)
            && let Ok(doc) = storey_map::read_osm(t, "ropod_brsu.osm")
            && let Ok((g, _)) = storey_map::graph_from_osm(&doc, "ropod_brsu.osm", None)
        {
            let _ = storey_map::validate(&g);
        }
    }
    let Some(rmf) = data("buildings/rmf", "triple_H.building.yaml") else { return };
    for v in variants(&rmf) {
        if let Some(t) = text(&v)
            && let Ok(g) = storey_map::import_rmf(t, "triple_H.building.yaml")
        {
            let _ = storey_map::validate(&g);
        }
    }
    // A manifest as storey writes it.
    let Some(hotel) = storey_testdata::file("buildings/rmf", "hotel.building.yaml") else { return };
    let dir = tempfile::tempdir().expect("dir");
    let g = storey_map::import_rmf_file(&hotel).expect("hotel");
    storey_map::Bundle::create(dir.path(), &g, storey_map::Projection { lat0: 0.0, lon0: 0.0 }, None).expect("bundle");
    let manifest = std::fs::read(dir.path().join(storey_map::MANIFEST)).expect("manifest");
    for v in variants(&manifest) {
        if let Some(t) = text(&v) {
            let _ = storey_map::Manifest::parse(t, "storey-map.toml");
        }
    }
}

#[test]
fn building_specs_survive_cut_and_mutated_built_ins() {
    for spec in [storey_sim::BUILDING_A, storey_sim::BUILDING_B] {
        for v in variants(spec.as_bytes()) {
            if let Some(t) = text(&v)
                && let Ok(s) = storey_sim::BuildingSpec::parse(t, "spec.toml")
            {
                let w = storey_sim::World::new(s);
                assert!(!w.floors.is_empty());
            }
        }
    }
}

#[test]
fn sensor_readers_survive_cut_and_mutated_real_files() {
    let Some(pcap) = data("lidar-ouster", "OS-1-128_v2.3.0_1024x10_lb_n3.pcap") else { return };
    let head = &pcap[..pcap.len().min(256 * 1024)];
    for v in variants(head) {
        let _ = storey_drivers::datagrams(&v, "ouster.pcap");
    }
    let Some(meta) = data("lidar-ouster", "OS-1-128_v2.3.0_1024x10.json") else { return };
    for v in variants(&meta) {
        if let Some(t) = text(&v)
            && let Ok(info) = storey_drivers::SensorInfo::parse(t, "meta.json")
        {
            let mut asm = storey_drivers::FrameAssembler::new(info);
            let _ = asm.push(&v);
        }
    }
}

/// The ROS 2 bag readers (storey-record) on a bag a third party wrote of the real Ouster
/// frames (STOREY_BAGS, see .ci/run): each message decoder on cut and mutated messages of
/// its type, the MCAP storage on cut and mutated files. An error or a sane value.
#[test]
fn bag_readers_survive_cut_and_mutated_bags() {
    use storey_record::{Bag, cdr};
    let Some(bags) = storey_testdata::made("STOREY_BAGS", "scripts/ouster_bags.py writes the bags") else { return };
    let bag = Bag::open(&bags.join("mcap_ouster")).expect("bag");
    let first = |topic: &str, ty: &str| bag.messages(topic, ty).expect("messages").swap_remove(0).data;
    for v in variants(&first("/ouster/points", storey_record::POINT_CLOUD2)) {
        if let Ok(c) = cdr::point_cloud2(&v) {
            assert!(c.cloud.len() <= v.len(), "{} points from {} bytes", c.cloud.len(), v.len());
        }
    }
    for v in variants(&first("/odom", storey_record::ODOMETRY)) {
        if let Ok(o) = cdr::odometry(&v) {
            assert!(o.pose.translation.vector.iter().all(|x| x.is_finite()));
        }
    }
    for v in variants(&first("/ouster/imu", storey_record::IMU)) {
        let _ = cdr::imu(&v);
    }
    let file = bags.join("mcap_ouster/mcap_ouster.mcap");
    let bytes = std::fs::read(&file).expect("read");
    let tmp = tempfile::tempdir().expect("dir");
    let path = tmp.path().join("v.mcap");
    for v in variants(&bytes).into_iter().step_by(3) {
        std::fs::write(&path, &v).expect("write");
        if let Ok(b) = Bag::open(&path) {
            for t in b.topics() {
                if let Ok(m) = b.messages(&t.name, &t.type_name) {
                    assert!(m.len() <= t.count, "{}: {} of {}", t.name, m.len(), t.count);
                }
            }
        }
    }
}

/// The image reader of `storey tags` (`storey_perceive::apriltag::decode_gray`) on a real
/// photo of the AprilTag test set (JPEG) and a tag of the family's bitmaps (PNG), cut and
/// mutated: an error naming the file, or an image whose pixels fill its size.
#[test]
fn image_reader_survives_cut_and_mutated_real_images() {
    use storey_perceive::apriltag::{MAX_IMAGE_PIXELS, decode_gray};
    let (Some(jpg), Some(png)) = (
        data("apriltag/apriltag_test", "33369213973_9d9bb4cc96_c.jpg"),
        data("apriltag/tag36h11", "tag36_11_00000.png"),
    ) else {
        return;
    };
    for (file, bytes) in [("photo.jpg", jpg), ("tag.png", png)] {
        let mut decoded = 0;
        for v in variants(&bytes) {
            match decode_gray(&v, file) {
                Ok((w, h, px)) => {
                    assert!(px.len() == w * h && (w * h) as u64 <= MAX_IMAGE_PIXELS, "{file}: {w} x {h}");
                    decoded += 1;
                }
                Err(e) => assert!(e.to_string().contains(file), "{e}"),
            }
        }
        assert!(decoded > 0, "{file}: some variants still decode");
    }
}
