//! Any bytes into the PCD reader: an error or a cloud, never a panic; a cloud it reads
//! writes back in every encoding and reads again with the same number of points.
#![no_main]
use libfuzzer_sys::fuzz_target;
use storey_cloud::{PcdEncoding, read_pcd, write_pcd};

fuzz_target!(|data: &[u8]| {
    if let Ok(cloud) = read_pcd(data, "fuzz") {
        for enc in [PcdEncoding::Ascii, PcdEncoding::Binary, PcdEncoding::BinaryCompressed] {
            let bytes = write_pcd(&cloud, enc, "fuzz").expect("small clouds always encode");
            let back = read_pcd(&bytes, "rewritten").expect("what we write we read");
            assert_eq!(back.len(), cloud.len());
            assert_eq!(back.fields().len(), cloud.fields().len());
        }
    }
});
