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
    let lidar: Vec<&[u8]> = grams.iter().filter(|g| g.dst_port == 7502).map(|g| g.payload.as_ref()).collect();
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

/// Ethernet + IPv4 frames of UDP datagram `(dst_port, payload)` with IP id `id`, cut into
/// fragments of at most `mtu` bytes of IP packet (as a 1500-byte MTU network carries a
/// 24.8 kB lidar packet).
fn fragments(dst_port: u16, payload: &[u8], id: u16, mtu: usize) -> Vec<Vec<u8>> {
    let mut udp = Vec::with_capacity(payload.len() + 8);
    udp.extend_from_slice(&7502u16.to_be_bytes());
    udp.extend_from_slice(&dst_port.to_be_bytes());
    udp.extend_from_slice(&((payload.len() + 8) as u16).to_be_bytes());
    udp.extend_from_slice(&[0, 0]);
    udp.extend_from_slice(payload);
    let piece = (mtu - 20) / 8 * 8;
    udp.chunks(piece)
        .enumerate()
        .map(|(k, chunk)| {
            let more = (k + 1) * piece < udp.len();
            let flags = (if more { 0x2000u16 } else { 0 }) | ((k * piece / 8) as u16);
            let mut f = vec![0u8; 12];
            f.extend_from_slice(&0x0800u16.to_be_bytes());
            f.extend_from_slice(&[0x45, 0]);
            f.extend_from_slice(&((chunk.len() + 20) as u16).to_be_bytes());
            f.extend_from_slice(&id.to_be_bytes());
            f.extend_from_slice(&flags.to_be_bytes());
            f.extend_from_slice(&[64, 17, 0, 0, 192, 168, 1, 10, 192, 168, 1, 1]);
            f.extend_from_slice(chunk);
            f
        })
        .collect()
}

/// A classic pcap (µs, Ethernet) of `frames`.
fn pcap_of(frames: &[Vec<u8>]) -> Vec<u8> {
    let mut out = Vec::new();
    for v in [0xA1B2C3D4u32, 0x0004_0002, 0, 0, 65535, 1] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for (k, f) in frames.iter().enumerate() {
        for v in [1000 + k as u32 / 1000, (k as u32 % 1000) * 1000, f.len() as u32, f.len() as u32] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(f);
    }
    out
}

/// The recording as it would be captured on a 1500-byte-MTU network: every lidar packet in
/// 17 IP fragments, some datagrams' fragments reversed, some interleaved with the next
/// datagram's. Reassembled, it decodes to exactly the frames of the original capture; a
/// lost fragment loses that one packet (counted), a frame goes partial, the rest decodes.
#[test]
fn ip_fragmented_capture_reassembles_to_the_same_frames() {
    let Some((dir, info)) = setup() else { return };
    let path = dir.join("OS-1-128_v2.3.0_1024x10_lb_n3.pcap");
    let whole = read_pcap(&path, &info).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (grams, _) = datagrams(&bytes, "t.pcap").unwrap();
    let build = |lose: Option<(usize, usize)>| {
        let mut frames = Vec::new();
        let per: Vec<Vec<Vec<u8>>> = grams
            .iter()
            .enumerate()
            .map(|(k, g)| {
                let mut f = fragments(g.dst_port, &g.payload, k as u16, 1500);
                if k % 3 == 1 {
                    f.reverse();
                }
                if let Some((gram, piece)) = lose
                    && gram == k
                {
                    f.remove(piece);
                }
                f
            })
            .collect();
        let mut k = 0;
        while k < per.len() {
            if k % 5 == 0 && k + 1 < per.len() {
                // Two datagrams' fragments alternating.
                let (a, b) = (&per[k], &per[k + 1]);
                for i in 0..a.len().max(b.len()) {
                    frames.extend(a.get(i).cloned());
                    frames.extend(b.get(i).cloned());
                }
                k += 2;
            } else {
                frames.extend(per[k].iter().cloned());
                k += 1;
            }
        }
        pcap_of(&frames)
    };
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("fragmented.pcap");
    let capture = build(None);
    let (again, dropped) = datagrams(&capture, "fragmented.pcap").unwrap();
    assert!(dropped.is_empty(), "{dropped:?}");
    assert_eq!(again.len(), grams.len());
    // The same datagrams (interleaved pairs may complete in either order).
    let sorted = |g: &[Datagram]| {
        let mut v: Vec<(u16, Vec<u8>)> = g.iter().map(|d| (d.dst_port, d.payload.to_vec())).collect();
        v.sort();
        v
    };
    assert!(sorted(&again) == sorted(&grams));
    std::fs::write(&file, &capture).unwrap();
    let replay = read_pcap(&file, &info).unwrap();
    assert_eq!(replay.stats, whole.stats);
    for (a, b) in replay.clouds.iter().zip(&whole.clouds) {
        assert_eq!(a.points(), b.points());
        assert_eq!(a.field_f32("t"), b.field_f32("t"));
    }
    // One fragment of lidar packet 100 (frame 1796) lost.
    let lidar_100 = grams.iter().enumerate().filter(|(_, g)| g.dst_port == 7502).nth(100).unwrap().0;
    std::fs::write(&file, build(Some((lidar_100, 4)))).unwrap();
    let replay = read_pcap(&file, &info).unwrap();
    assert_eq!(replay.stats.errors.get("fragmented"), Some(&1), "{:?}", replay.stats);
    assert_eq!(replay.stats.packets, 191);
    let complete: Vec<bool> = replay.frames.iter().map(|f| f.complete).collect();
    assert_eq!(complete, [true, false, true]);
}

/// The other profiles, verified against packets the vendor's ouster-sdk encoded
/// (`scripts/ouster_profiles.py`: the recording's frames re-encoded as LEGACY,
/// RNG19_RFL8_SIG16_NIR16 and its DUAL variant, with signal, near-IR and a second return
/// filled in so that reading the wrong bytes shows). Each must decode to exactly the
/// clouds of the original RNG15 recording. `.ci/run` makes them (ouster-sdk from PyPI) and
/// names the folder in STOREY_OUSTER_PROFILES; without it the test says so and passes,
/// unless STOREY_REQUIRE_DATA is set.
#[test]
fn other_profiles_decode_like_the_vendor_encodes_them() {
    let Some((dir, info)) = setup() else { return };
    let Some(made) = storey_testdata::made("STOREY_OUSTER_PROFILES", "scripts/ouster_profiles.py makes the packets")
    else {
        return;
    };
    let original = read_pcap(&dir.join("OS-1-128_v2.3.0_1024x10_lb_n3.pcap"), &info).unwrap();
    for (name, profile) in [
        ("LEGACY", Profile::Legacy),
        ("RNG19_RFL8_SIG16_NIR16", Profile::Rng19Rfl8Sig16Nir16),
        ("RNG19_RFL8_SIG16_NIR16_DUAL", Profile::Rng19Rfl8Sig16Nir16Dual),
    ] {
        let other = SensorInfo::from_file(&made.join(format!("{name}.json"))).unwrap();
        assert_eq!(other.profile, profile, "{name}");
        let replay = read_pcap(&made.join(format!("{name}.pcap")), &other).unwrap();
        assert!(replay.stats.errors.is_empty(), "{name}: {:?}", replay.stats);
        assert_eq!(replay.stats.complete_frames, 3, "{name}");
        for ((f, a), (g, b)) in
            replay.frames.iter().zip(&replay.clouds).zip(original.frames.iter().zip(&original.clouds))
        {
            assert_eq!(f.frame_id, g.frame_id, "{name}");
            assert_eq!(f.timestamp_ns(), g.timestamp_ns(), "{name}");
            assert_eq!(f.range_mm, g.range_mm, "{name} frame {}", f.frame_id);
            assert_eq!(a.points(), b.points(), "{name} frame {}", f.frame_id);
            assert_eq!(a.field_f32("t"), b.field_f32("t"), "{name}");
            assert_eq!(a.field_f32("intensity"), b.field_f32("intensity"), "{name}");
        }
        eprintln!("{name}: {} packets, 3 frames identical to the RNG15 recording's", replay.stats.packets);
    }
}
