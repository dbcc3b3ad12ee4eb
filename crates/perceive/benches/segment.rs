//! storey's own segmentation network on one front image (`cargo bench -p storey-perceive
//! --bench segment`): the resize and normalisation, the ONNX graph on storey's runtime, the
//! argmax, on one thread, facing car A1's shut mirror door in building B's lobby.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use storey_perceive::apriltag::GrayImage;
use storey_perceive::{OnnxSegmenter, Segmenter};
use storey_sim::{BuildingSpec, CameraModel, Sim};

fn bench(c: &mut Criterion) {
    let mut sim = Sim::new(BuildingSpec::builtin("B").expect("B"));
    sim.people.clear();
    sim.place_robot("1", [5.4, 8.6, -std::f64::consts::FRAC_PI_2]).expect("robot");
    let img = sim.camera_image(&CameraModel::front()).expect("image");
    let gray = GrayImage::new(img.width, img.height, &img.pixels).expect("gray");
    let mut net = OnnxSegmenter::builtin().expect("the network");
    let mut group = c.benchmark_group("segment");
    group.sample_size(20);
    group.bench_function("OnnxSegmenter::builtin, 640 x 480 front image", |b| {
        b.iter(|| std::hint::black_box(net.segment(std::hint::black_box(&gray)).expect("labels")))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
