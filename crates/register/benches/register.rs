//! Registration on the real scan pair (`shared/data/lidar`), as
//! `shared/bench/small_gicp_peer.py` runs small_gicp: downsampling 0.25 m, covariances
//! from k neighbours, VGICP at 1.0 m; NDT with a 0.25 m target, 0.5 m source, 1 m cells.
//! Each method end to end (`register`: filter + downsample + prepare + align) and the
//! alignment alone on prepared clouds, at 1 and 2 threads.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Isometry3;
use storey_cloud::{read, remove_invalid, voxel_downsample};
use storey_register::*;

fn registration(c: &mut Criterion) {
    let Some(dir) = storey_testdata::dir("lidar") else { return };
    let raw = |f: &str| read(&dir.join(f)).expect("scan").into_points();
    let (target, source) = (raw("small_gicp_target.ply"), raw("small_gicp_source.ply"));
    let clean = |p: &[[f32; 3]], leaf| {
        let c = remove_invalid(&storey_cloud::PointCloud::from_points(p.to_vec()), 0.0, f32::INFINITY);
        voxel_downsample(c.points(), leaf).expect("downsample")
    };
    let s = Settings::default();
    let cov = s.covariance;
    let id = Isometry3::identity();
    let gt = GaussianCloud::new(clean(&target, 0.25), &cov, "target").expect("target");
    let gs = GaussianCloud::new(clean(&source, 0.25), &cov, "source").expect("source");
    let vmap = GaussianVoxelMap::new(gt.clone(), 1.0).expect("voxels");
    let ndt_map = NdtMap::new(&clean(&target, 0.25), &NdtMapOptions::default()).expect("ndt");
    let ndt_src = clean(&source, 0.5);
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        let mut g = c.benchmark_group(format!("threads_{threads}"));
        for (name, method, leaf, target_leaf) in [
            ("gicp", MethodKind::Gicp, 0.25, None),
            ("vgicp", MethodKind::Vgicp, 0.25, None),
            ("ndt", MethodKind::Ndt, 0.5, Some(0.25)),
        ] {
            let st = Settings { method, downsample_m: leaf, target_downsample_m: target_leaf, ..s };
            g.bench_function(format!("{name}_end_to_end"), |b| {
                b.iter(|| pool.install(|| register(&target, &source, &id, &st, &mut |_, _| {}).expect("register")))
            });
        }
        g.bench_function("gicp_align_only", |b| {
            b.iter(|| pool.install(|| align_gicp(&gt, &gs, &id, &s.gicp).expect("gicp")))
        });
        g.bench_function("vgicp_align_only", |b| {
            b.iter(|| pool.install(|| align_vgicp(&vmap, &gs, &id, &s.vgicp).expect("vgicp")))
        });
        g.bench_function("ndt_align_only", |b| {
            b.iter(|| pool.install(|| align_ndt(&ndt_map, &ndt_src, &id, &s.ndt).expect("ndt")))
        });
        g.finish();
    }
}

criterion_group!(benches, registration);
criterion_main!(benches);
