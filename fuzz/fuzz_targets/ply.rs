//! Any bytes into the PLY reader: an error or a cloud, never a panic; a cloud it reads
//! writes back in every encoding and reads again with the same number of points.
#![no_main]
use libfuzzer_sys::fuzz_target;
use storey_cloud::{PlyEncoding, read_ply, write_ply};

fuzz_target!(|data: &[u8]| {
    if let Ok(cloud) = read_ply(data, "fuzz") {
        for enc in [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian, PlyEncoding::BinaryBigEndian] {
            let bytes = write_ply(&cloud, enc, "fuzz").expect("PLY-read clouds have PLY types");
            let back = read_ply(&bytes, "rewritten").expect("what we write we read");
            assert_eq!(back.len(), cloud.len());
        }
    }
});
