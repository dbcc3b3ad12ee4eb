//! Recording and bag-reading hot paths (`cargo bench -p storey-record`): one LiDAR sweep of
//! the real Ouster recording (107,647 points) written as a `foxglove.PointCloud` message
//! (JSON, base64, zstd chunks), and the same sweep decoded from a `sensor_msgs/PointCloud2`
//! (ouster-ros's 48-byte layout) as a bag hands it over.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use storey_record::{RecordOptions, Recorder, cdr};

/// The first real frame's points, or a synthetic ring when the shared data is absent.
fn sweep() -> Vec<[f32; 3]> {
    let path = storey_testdata::dir("lidar-ouster").map(|d| d.join("os1-128_001795.pcd"));
    match path.and_then(|p| storey_cloud::read(&p).ok()) {
        Some(c) => c.points().to_vec(),
        None => (0..107_647).map(|i| [(i as f32 * 0.01).cos() * 10.0, (i as f32 * 0.01).sin() * 10.0, 0.5]).collect(),
    }
}

/// A little-endian PointCloud2 message of `points` in ouster-ros's layout.
fn point_cloud2(points: &[[f32; 3]]) -> Vec<u8> {
    let mut m = vec![0u8, 1, 0, 0];
    let put = |m: &mut Vec<u8>, b: &[u8], align: usize| {
        while !(m.len() - 4).is_multiple_of(align) {
            m.push(0);
        }
        m.extend_from_slice(b);
    };
    let string = |m: &mut Vec<u8>, s: &str| {
        put(m, &(s.len() as u32 + 1).to_le_bytes(), 4);
        m.extend_from_slice(s.as_bytes());
        m.push(0);
    };
    put(&mut m, &10u32.to_le_bytes(), 4);
    put(&mut m, &0u32.to_le_bytes(), 4);
    string(&mut m, "os_sensor");
    put(&mut m, &1u32.to_le_bytes(), 4);
    put(&mut m, &(points.len() as u32).to_le_bytes(), 4);
    let fields = [("x", 0u32, 7u8), ("y", 4, 7), ("z", 8, 7), ("intensity", 16, 7), ("t", 20, 6), ("ring", 26, 4)];
    put(&mut m, &(fields.len() as u32).to_le_bytes(), 4);
    for (name, offset, datatype) in fields {
        string(&mut m, name);
        put(&mut m, &offset.to_le_bytes(), 4);
        m.push(datatype);
        put(&mut m, &1u32.to_le_bytes(), 4);
    }
    m.push(0);
    put(&mut m, &48u32.to_le_bytes(), 4);
    put(&mut m, &(48 * points.len() as u32).to_le_bytes(), 4);
    put(&mut m, &(48 * points.len() as u32).to_le_bytes(), 4);
    for (i, p) in points.iter().enumerate() {
        let mut b = [0u8; 48];
        for (k, v) in p.iter().enumerate() {
            b[4 * k..4 * k + 4].copy_from_slice(&v.to_le_bytes());
        }
        b[20..24].copy_from_slice(&((i as u32 % 1024) * 97_656).to_le_bytes());
        m.extend_from_slice(&b);
    }
    m.push(1);
    m
}

fn bench(c: &mut Criterion) {
    let points = sweep();
    let dir = tempfile::tempdir().expect("dir");
    let mut rec =
        Recorder::create(&dir.path().join("bench.mcap"), RecordOptions { sweep_decimation: 1, ..Default::default() })
            .expect("recorder");
    let mut t = 0.0;
    c.bench_function("Recorder::point_cloud (one 107,647-point sweep)", |b| {
        b.iter(|| {
            t += 0.1;
            rec.point_cloud("/lidar/points", t, "lidar", std::hint::black_box(&points)).expect("write")
        })
    });
    let message = point_cloud2(&points);
    c.bench_function("cdr::point_cloud2 (one 107,647-point sweep, 48-byte points)", |b| {
        b.iter(|| cdr::point_cloud2(std::hint::black_box(&message)).expect("decode").cloud.len())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
