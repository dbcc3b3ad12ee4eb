//! Oracle: the real OS1-128 recording in `shared/data/lidar-ouster`, decoded by us, against
//! the PCDs the vendor's ouster-sdk made from it (README: same points, same order).

use storey_cloud::{FieldData, read};
use storey_drivers::*;

fn setup() -> Option<(std::path::PathBuf, SensorInfo)> {
    let dir = storey_testdata::dir("lidar-ouster")?;
    let info = SensorInfo::from_file(&dir.join("OS-1-128_v2.3.0_1024x10.json")).unwrap();
    Some((dir, info))
}

#[test]
fn frames_match_ouster_sdk_point_for_point() {
    let Some((dir, info)) = setup() else { return };
    assert_eq!(info.profile, Profile::Rng15Rfl8Nir8);
    assert_eq!((info.columns_per_frame, info.pixels_per_column, info.columns_per_packet), (1024, 128, 16));
    let replay = read_pcap(&dir.join("OS-1-128_v2.3.0_1024x10_lb_n3.pcap"), &info).unwrap();
    assert_eq!(replay.stats.packets, 192);
    assert_eq!(replay.stats.complete_frames, 3);
    assert!(replay.stats.errors.is_empty(), "{:?}", replay.stats);
    let ids: Vec<u16> = replay.frames.iter().map(|f| f.frame_id).collect();
    assert_eq!(ids, [1795, 1796, 1797]);
    // frames.json: frame timestamps (first valid column), ns.
    let stamps = [991_587_364_520u64, 991_687_315_250, 991_787_323_080];
    for (k, (frame, ours)) in replay.frames.iter().zip(&replay.clouds).enumerate() {
        assert_eq!(frame.timestamp_ns(), Some(stamps[k]));
        let sdk = read(&dir.join(format!("os1-128_{:06}.pcd", frame.frame_id))).unwrap();
        assert_eq!(ours.len(), sdk.len(), "frame {}", frame.frame_id);
        let (FieldData::U16(r1), FieldData::U16(r2)) =
            (&ours.field("ring").unwrap().data, &sdk.field("ring").unwrap().data)
        else {
            panic!("ring is u16")
        };
        assert_eq!(r1, r2, "same ring for every point, so the same pixels in the same order");
        let (t1, t2) = (ours.field_f32("t").unwrap(), sdk.field_f32("t").unwrap());
        let (i1, i2) = (ours.field_f32("intensity").unwrap(), sdk.field_f32("intensity").unwrap());
        let mut worst = 0f32;
        for i in 0..ours.len() {
            let (a, b) = (ours.points()[i], sdk.points()[i]);
            worst = worst.max((0..3).map(|j| (a[j] - b[j]).abs()).fold(0.0, f32::max));
            assert!((t1[i] - t2[i]).abs() < 1e-7, "frame {} point {i}: t {} vs {}", frame.frame_id, t1[i], t2[i]);
            assert_eq!(i1[i], i2[i], "reflectivity");
        }
        assert!(worst < 1e-3, "frame {}: worst xyz difference {worst} m", frame.frame_id);
        eprintln!("frame {}: {} points, worst xyz difference {:.2e} m", frame.frame_id, ours.len(), worst);
    }
}

#[test]
fn bad_packets_are_counted_and_the_stream_goes_on() {
    let Some((dir, info)) = setup() else { return };
    let bytes = std::fs::read(dir.join("OS-1-128_v2.3.0_1024x10_lb_n3.pcap")).unwrap();
    let (grams, _) = datagrams(&bytes, "t.pcap").unwrap();
    let lidar: Vec<&[u8]> = grams.iter().filter(|g| g.dst_port == 7502).map(|g| g.payload).collect();
    assert_eq!(lidar.len(), 192);
    let mut asm = FrameAssembler::new(info.clone());
    let mut stats = Stats::default();
    let mut frames = Vec::new();
    for (k, p) in lidar.iter().enumerate() {
        let mut p = p.to_vec();
        if k == 5 {
            p.truncate(1000); // truncated
        }
        if k == 70 {
            p[7] ^= 0xFF; // another sensor's serial
        }
        match asm.push(&p) {
            Ok(done) => frames.extend(done),
            Err(e) => stats.count(&e),
        }
    }
    frames.extend(asm.flush());
    assert_eq!(stats.errors.get("size"), Some(&1));
    assert_eq!(stats.errors.get("wrong_sensor"), Some(&1));
    let complete: Vec<bool> = frames.iter().map(|f| f.complete).collect();
    assert_eq!(complete, [false, false, true], "the two frames that lost a packet are partial");
    // Metadata of another profile: every packet is the wrong size, none decodes.
    let mut other = info.clone();
    other.profile = Profile::Rng19Rfl8Sig16Nir16;
    let mut asm = FrameAssembler::new(other);
    assert!(lidar.iter().all(|p| matches!(asm.push(p), Err(PacketError::Size { expected: 24832, got: 8448 }))));
    // Broken captures and metadata are errors naming the place.
    assert!(datagrams(b"nope", "x.pcap").unwrap_err().to_string().contains("x.pcap"));
    assert!(datagrams(&bytes[..30], "cut.pcap").is_err());
    let m = SensorInfo::parse(r#"{"data_format": {"columns_per_frame": 1024}}"#, "m.json").unwrap_err().to_string();
    assert!(m.contains("m.json") && m.contains("columns_per_packet"), "{m}");
}

/// Live input on loopback: the recording's packets sent to a local port assemble into the
/// same three frames as the capture gives.
#[test]
fn udp_loopback_gives_the_capture_frames() {
    let Some((dir, info)) = setup() else { return };
    let path = dir.join("OS-1-128_v2.3.0_1024x10_lb_n3.pcap");
    let from_file = read_pcap(&path, &info).unwrap();
    let mut source = UdpSource::bind("127.0.0.1:0".parse().unwrap(), std::time::Duration::from_millis(50)).unwrap();
    let to = source.local_addr().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    // At the recorded pace, as the sensor sends: the socket buffer (~25 packets) covers
    // ~40 ms of receiver stalls; flat out, a loaded machine drops packets.
    let sender = std::thread::spawn(move || replay_pcap_to(&bytes, "pcap", to, Some(1.0)).unwrap());
    let mut frames = Vec::new();
    let stats = source.run(&info, 3, std::time::Duration::from_secs(5), |f| frames.push(f)).unwrap();
    assert_eq!(sender.join().unwrap(), 192);
    assert_eq!(stats.complete_frames, 3, "{stats:?}");
    assert!(stats.errors.is_empty());
    let lut = XyzLut::new(&info);
    for (f, want) in frames.iter().zip(&from_file.clouds) {
        assert!(f.complete);
        assert!(lut.cloud(&info, f).points() == want.points(), "frame {}", f.frame_id);
    }
}
