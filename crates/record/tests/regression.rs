//! Inputs that crashed a reader, kept so they never do again.

use storey_record::bag::Bag;

/// Opens `name` (from `tests/data`) as a bag and reads every topic: errors naming the file,
/// or values; never a panic or a huge allocation.
fn read_all(name: &str) {
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crash.mcap");
    std::fs::copy(&src, &path).unwrap();
    match Bag::open(&path) {
        Err(e) => assert!(e.to_string().contains("crash.mcap"), "{e}"),
        Ok(bag) => {
            for t in bag.topics().to_vec() {
                if let Err(e) = bag.messages(&t.name, &t.type_name) {
                    assert!(e.to_string().contains("crash.mcap"), "{e}");
                }
            }
        }
    }
}

/// Found by `fuzz/fuzz_targets/bag.rs`: a record inside a chunk whose length is near 2⁶⁴
/// overflowed inside the `mcap` crate's message stream (a panic). Now an error naming the
/// file.
#[test]
fn an_mcap_record_length_near_2_pow_64_is_an_error() {
    read_all("fuzz-mcap-record-length-overflow.mcap");
}

/// Found by the same target: a channel record whose string claims 2.3 GB made the `mcap`
/// crate reserve that much before reading it (out of memory). Now an error.
#[test]
fn an_mcap_string_longer_than_its_record_is_an_error() {
    read_all("fuzz-mcap-string-length.mcap");
}

/// An MCAP file of one `std_msgs/msg/String` topic in uncompressed chunks, written by the
/// `mcap` crate; returns its bytes and the offset of a message's payload.
fn small_mcap() -> (Vec<u8>, usize) {
    let mut out = std::io::Cursor::new(Vec::new());
    {
        let options = mcap::WriteOptions::new().compression(None).chunk_size(Some(4096));
        let mut w = options.create(&mut out).unwrap();
        let schema = w.add_schema("std_msgs/msg/String", "ros2msg", b"string data").unwrap();
        let ch = w.add_channel(schema, "/chatter", "cdr", &Default::default()).unwrap();
        for i in 0..20u32 {
            let header =
                mcap::records::MessageHeader { channel_id: ch, sequence: i, log_time: i as u64, publish_time: 0 };
            w.write_to_known_channel(&header, b"\0\x01\0\0\x06\0\0\0MARKER\0").unwrap();
        }
        w.finish().unwrap();
    }
    let bytes = out.into_inner();
    let at = bytes.windows(6).position(|w| w == b"MARKER").unwrap();
    (bytes, at)
}

/// Issue 48.6: chunk CRCs were not checked, so a flipped byte inside a chunk reached the
/// messages. Now the chunk is refused before any of its messages is handed out.
#[test]
fn an_mcap_chunk_whose_crc_does_not_match_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let (mut bytes, at) = small_mcap();
    let good = dir.path().join("good.mcap");
    std::fs::write(&good, &bytes).unwrap();
    let bag = Bag::open(&good).expect("the written file reads");
    assert_eq!(bag.messages("/chatter", "std_msgs/msg/String").unwrap().len(), 20);
    bytes[at] = b'N';
    let bad = dir.path().join("flipped.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    let e = Bag::open(&bad).err().expect("a CRC mismatch").to_string();
    assert!(e.contains("flipped.mcap") && e.to_ascii_lowercase().contains("crc"), "{e}");
}

/// Issue 48.6: a bag's `metadata.yaml` could name files outside its folder
/// (`relative_file_paths: [/etc/passwd]` was opened). Absolute paths, `..` and symbolic
/// links that lead out are refused, naming the entry.
#[test]
fn a_metadata_file_naming_files_outside_the_bag_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, _) = small_mcap();
    let outside = dir.path().join("outside.mcap");
    std::fs::write(&outside, &bytes).unwrap();
    let bag = dir.path().join("bag");
    std::fs::create_dir(&bag).unwrap();
    std::fs::write(bag.join("in.mcap"), &bytes).unwrap();
    #[cfg(unix)]
    std::os::unix::fs::symlink(&outside, bag.join("link.mcap")).unwrap();
    let meta = |file: &str| {
        let text = format!(
            "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  relative_file_paths:\n    - {file}\n"
        );
        std::fs::write(bag.join("metadata.yaml"), text).unwrap();
    };
    meta("in.mcap");
    Bag::open(&bag).expect("a file inside the bag");
    let mut refused = vec!["/etc/passwd", "../outside.mcap", "sub/../../outside.mcap"];
    if cfg!(unix) {
        refused.push("link.mcap");
    }
    for f in refused {
        meta(f);
        let e = Bag::open(&bag).err().unwrap_or_else(|| panic!("{f} was opened")).to_string();
        assert!(e.contains("metadata.yaml") && e.contains(f), "{f}: {e}");
    }
}

/// Issue 48.6: a `.db3` bag whose `messages` is a recursive VIEW hung `storey replay
/// --bag`. rosbag2's tables must be tables; anything else is refused before a query runs.
#[test]
fn a_sqlite_bag_whose_messages_are_a_view_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("view.db3");
    {
        let db = rusqlite::Connection::open(&path).unwrap();
        db.execute_batch(
            "CREATE TABLE topics (id INTEGER PRIMARY KEY, name TEXT, type TEXT, serialization_format TEXT);
             INSERT INTO topics VALUES (1, '/chatter', 'std_msgs/msg/String', 'cdr');
             CREATE VIEW messages AS WITH RECURSIVE r(id, topic_id, timestamp, data) AS
               (SELECT 1, 1, 0, x'00' UNION ALL SELECT id + 1, 1, timestamp + 1, data FROM r)
             SELECT * FROM r;",
        )
        .unwrap();
    }
    let t0 = std::time::Instant::now();
    let e = Bag::open(&path).err().expect("a view").to_string();
    assert!(e.contains("view.db3") && e.contains("`messages` is a view"), "{e}");
    assert!(t0.elapsed() < std::time::Duration::from_secs(5));
}
