//! Decoding one 1024x10 OS1-128 frame (64 RNG15 packets of the real recording) into a
//! range image, the image into a `PointCloud` through the XYZ table, and both together;
//! one core.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use storey_drivers::{FrameAssembler, SensorInfo, XyzLut, datagrams};

fn decode(c: &mut Criterion) {
    let Some(dir) = storey_testdata::dir("lidar-ouster") else { return };
    let info = SensorInfo::from_file(&dir.join("OS-1-128_v2.3.0_1024x10.json")).expect("metadata");
    let bytes = std::fs::read(dir.join("OS-1-128_v2.3.0_1024x10_lb_n3.pcap")).expect("pcap");
    let (grams, _) = datagrams(&bytes, "pcap").expect("capture");
    let frame: Vec<&[u8]> = grams.iter().filter(|g| g.dst_port == 7502).map(|g| g.payload.as_ref()).take(64).collect();
    let lut = XyzLut::new(&info);
    // The frame is finished by its last packet (or, were one missing, by the flush).
    let assemble = || {
        let mut asm = FrameAssembler::new(info.clone());
        let mut done = None;
        for p in &frame {
            done = done.or(asm.push(p).expect("packet"));
        }
        done.or_else(|| asm.flush()).expect("frame")
    };
    c.bench_function("ouster_frame_packets_to_image", |b| b.iter(assemble));
    let f = assemble();
    assert!(f.complete);
    c.bench_function("ouster_frame_image_to_cloud", |b| b.iter(|| lut.cloud(&info, &f)));
    // The figure: packets in, cloud out (target <= 2 ms on one core).
    c.bench_function("ouster_frame_packets_to_cloud", |b| b.iter(|| lut.cloud(&info, &assemble())));
}

criterion_group!(benches, decode);
criterion_main!(benches);
