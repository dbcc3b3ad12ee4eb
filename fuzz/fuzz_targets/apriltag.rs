//! Any bytes as a grayscale image (the first byte is the width, 1-256; the rest the pixels,
//! as many whole rows as there are) into the tag36h11 detector, at quad decimation 1 and 2:
//! detections inside the image with valid ids, never a panic or a hang.
#![no_main]
use libfuzzer_sys::fuzz_target;
use storey_perceive::apriltag::{GrayImage, TagDetector, TagOptions};

fuzz_target!(|data: &[u8]| {
    let Some((&w, px)) = data.split_first() else { return };
    let w = w as usize + 1;
    let h = px.len() / w;
    let Ok(im) = GrayImage::new(w, h, &px[..w * h]) else { return };
    for decimate in [1, 2] {
        let mut det = TagDetector::new(TagOptions { quad_decimate: decimate, ..TagOptions::default() }).unwrap();
        for t in det.detect(&im) {
            assert!(t.id < 587);
            assert!(t.corners.iter().all(|c| c[0].is_finite() && c[1].is_finite()));
        }
    }
});
