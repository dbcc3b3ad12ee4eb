//! Any bytes as an image file through `storey tags`' reader (`decode_gray`: PNG or JPEG,
//! bounded sizes), then, when it decodes to a small image, the tag36h11 detector: an error
//! or an image whose pixels fill its size and sane detections, never a panic, a hang or a
//! huge allocation.
#![no_main]
use libfuzzer_sys::fuzz_target;
use storey_perceive::apriltag::{GrayImage, MAX_IMAGE_PIXELS, TagDetector, TagOptions, decode_gray};

fuzz_target!(|data: &[u8]| {
    let Ok((w, h, px)) = decode_gray(data, "fuzz") else { return };
    assert!(px.len() == w * h && (w * h) as u64 <= MAX_IMAGE_PIXELS);
    if w * h > 1 << 18 {
        return;
    }
    let Ok(im) = GrayImage::new(w, h, &px) else { return };
    let mut det = TagDetector::new(TagOptions { quad_decimate: 2, ..TagOptions::default() }).unwrap();
    for t in det.detect(&im) {
        assert!(t.id < 587);
        assert!(t.corners.iter().all(|c| c[0].is_finite() && c[1].is_finite()));
    }
});
