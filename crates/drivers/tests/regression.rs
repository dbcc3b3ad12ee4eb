//! One test per defect found in storey-drivers (issue numbers of the project's tracker).

use std::net::UdpSocket;

/// Issue 17.4: a capture whose timestamps go backwards made the real-time replay subtract
/// past zero (a panic in debug builds, as the tests run, and a ~584-year sleep in release).
/// The real Ouster capture with its second packet stamped a second before the first replays.
#[test]
fn a_capture_whose_clock_steps_back_replays_without_waiting() {
    let Some(path) = storey_testdata::file("lidar-ouster", "OS-1-128_v2.3.0_1024x10_lb_n3.pcap") else { return };
    let mut pcap = std::fs::read(path).expect("pcap");
    // Classic pcap, little endian: a 24-byte file header, then records of a 16-byte header
    // (seconds, microseconds, captured length, original length) and the packet.
    assert_eq!(&pcap[..4], &[0xd4, 0xc3, 0xb2, 0xa1]);
    let first_len = u32::from_le_bytes(pcap[32..36].try_into().unwrap()) as usize;
    let second = 24 + 16 + first_len;
    let sec = u32::from_le_bytes(pcap[24..28].try_into().unwrap());
    pcap[second..second + 4].copy_from_slice(&(sec - 1).to_le_bytes());
    let sink = UdpSocket::bind("127.0.0.1:0").expect("sink");
    let to = sink.local_addr().expect("addr");
    let sent = storey_drivers::replay_pcap_to(&pcap, "stepped.pcap", to, Some(1.0)).expect("replay");
    assert!(sent > 100, "{sent} packets");
    // A speed so small no packet can be scheduled is an error, not a panic.
    let e = storey_drivers::replay_pcap_to(&pcap, "slow.pcap", to, Some(1e-300)).unwrap_err().to_string();
    assert!(e.contains("slow.pcap") && e.contains("speed"), "{e}");
}

fn metadata_with(edit: impl Fn(&mut serde_json::Value)) -> Option<Result<storey_drivers::SensorInfo, String>> {
    let path = storey_testdata::file("lidar-ouster", "OS-1-128_v2.3.0_1024x10.json")?;
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    edit(&mut v["data_format"]);
    Some(storey_drivers::SensorInfo::parse(&v.to_string(), "meta.json").map_err(|e| e.to_string()))
}

/// Issue 17.5: absurd `columns_per_frame` / `pixels_per_column` overflowed or aborted on
/// allocation in frame assembly; they are errors naming the field. A column window that
/// wraps around column 0 (start > end), valid on real sensors, was rejected.
#[test]
fn absurd_frame_sizes_are_errors_and_wrapping_windows_are_taken() {
    let Some(ok) = metadata_with(|_| {}) else { return };
    assert_eq!(ok.expect("the real metadata").window_columns(), 1024);
    for (field, value) in
        [("columns_per_frame", 1u64 << 40), ("pixels_per_column", 1 << 30), ("columns_per_packet", 5000)]
    {
        let e = metadata_with(|d| d[field] = value.into()).expect("data").unwrap_err();
        assert!(e.contains("meta.json") && e.contains(field), "{field}: {e}");
    }
    let wrapped = metadata_with(|d| d["column_window"] = serde_json::json!([1000, 100])).expect("data").expect("wraps");
    assert_eq!(wrapped.column_window, (1000, 100));
    assert_eq!(wrapped.window_columns(), 24 + 101);
    for bad in [serde_json::json!([0, 1024]), serde_json::json!([-1, 5]), serde_json::json!([1.5, 5])] {
        let e = metadata_with(|d| d["column_window"] = bad.clone()).expect("data").unwrap_err();
        assert!(e.contains("column_window"), "{bad}: {e}");
    }
}
