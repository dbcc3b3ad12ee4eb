//! Times storey-perceive's tag36h11 detector on the AprilTag test photos as
//! `shared/bench/apriltag_peer.py` times the reference C library: the photo decoded to
//! luma first (ITU-R 601 weights, as the JPEG's Y plane), one warm-up run, then `--runs`
//! timed detections. Prints one JSON object: per photo the tags found and the median and
//! minimum milliseconds. Used by `bench/apriltag_vs_c.sh`.
//!
//! `cargo run --release -p storey-perceive --example tag_photos -- [--runs 15] [--data DIR] [--refine-edges 0|1] [--quad-decimate N]`

use std::time::Instant;
use storey_perceive::apriltag::{GrayImage, TagDetector, TagOptions, luma_601};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let runs: usize = arg("--runs").map_or(15, |s| s.parse().expect("--runs N"));
    let refine = arg("--refine-edges").is_none_or(|s| s != "0");
    let decimate: usize = arg("--quad-decimate").map_or(1, |s| s.parse().expect("--quad-decimate N"));
    let dir = arg("--data")
        .map(std::path::PathBuf::from)
        .or_else(|| storey_testdata::dir("apriltag/apriltag_test"))
        .expect("no data: pass --data DIR (shared/data/apriltag/apriltag_test)");
    let mut photos: Vec<_> = std::fs::read_dir(&dir)
        .expect("read --data")
        .map(|e| e.expect("read --data").path())
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .collect();
    photos.sort();
    let options = TagOptions { refine_edges: refine, quad_decimate: decimate, ..TagOptions::default() };
    let mut det = TagDetector::new(options).expect("options");
    let mut rows = Vec::new();
    for p in &photos {
        let img = image::open(p).expect("decode photo").to_rgb8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        let px = luma_601(img.as_raw());
        let im = GrayImage::new(w, h, &px).expect("image");
        let found = det.detect(&im).len();
        let mut t = Vec::with_capacity(runs);
        for _ in 0..runs {
            let t0 = Instant::now();
            std::hint::black_box(det.detect(&im));
            t.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        t.sort_by(f64::total_cmp);
        let name = p.file_stem().and_then(|s| s.to_str()).unwrap_or("?");
        rows.push(format!(
            "{{\"image\": \"{name}\", \"detected\": {found}, \"median\": {:.4}, \"min\": {:.4}}}",
            t[t.len() / 2],
            t[0]
        ));
    }
    println!(
        "{{\"runs\": {runs}, \"refine_edges\": {refine}, \"quad_decimate\": {decimate}, \"images\": [{}]}}",
        rows.join(", ")
    );
}
