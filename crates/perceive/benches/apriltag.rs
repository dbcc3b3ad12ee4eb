//! tag36h11 detection (`cargo bench -p storey-perceive --bench apriltag`), one thread: a
//! 640 × 480 synthetic page with four tags, and each real photo of the AprilTag test set
//! (799 × 533) when `../shared/data` is present. `bench/apriltag_vs_c.sh` times the same
//! photos beside the reference C library.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use storey_perceive::apriltag::{GrayImage, TagDetector, TagOptions, luma_601, render_tag};

fn bench(c: &mut Criterion) {
    let (w, h) = (640, 480);
    let mut page = vec![200u8; w * h];
    for (k, (x, y)) in [(20, 20), (340, 20), (20, 250), (340, 250)].into_iter().enumerate() {
        render_tag(k as u32, 20, &mut page, w, x, y).expect("tag fits");
    }
    let mut det = TagDetector::new(TagOptions::default()).expect("options");
    let im = GrayImage::new(w, h, &page).expect("image");
    assert_eq!(det.detect(&im).len(), 4);
    c.bench_function("tag36h11 detect (640x480 page, 4 tags)", |b| b.iter(|| det.detect(std::hint::black_box(&im))));
    let Some(dir) = storey_testdata::dir("apriltag/apriltag_test") else {
        return;
    };
    let mut photos: Vec<_> = std::fs::read_dir(&dir)
        .expect("photos")
        .map(|e| e.expect("photo").path())
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .collect();
    photos.sort();
    for p in photos {
        let img = image::open(&p).expect("decode").to_rgb8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        let px = luma_601(img.as_raw());
        let im = GrayImage::new(w, h, &px).expect("image");
        let name = p.file_stem().and_then(|s| s.to_str()).unwrap_or("?").to_owned();
        c.bench_function(&format!("tag36h11 detect ({name}, {w}x{h})"), |b| {
            b.iter(|| det.detect(std::hint::black_box(&im)))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
