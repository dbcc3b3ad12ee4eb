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
