//! storey-cloud's hot paths on the real scan pair (`shared/data/lidar`), at 1 and 2
//! threads: voxel downsampling (0.25 m) of the raw target, KD-tree build, k-nearest
//! queries and covariance estimation (k = 20) on the downsampled target, and reading the
//! binary PCD. The same stages as `shared/bench/small_gicp_peer.py`; the side-by-side
//! ratio is printed by `bench/cloud_vs_small_gicp.sh`.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use storey_cloud::{CovarianceOptions, KdTree, NearestNeighbors, estimate_covariances, read, voxel_downsample};

fn stages(c: &mut Criterion) {
    let Some(dir) = storey_testdata::dir("lidar") else { return };
    let pcd = dir.join("fast_gicp_251370668.pcd");
    let target = read(&dir.join("small_gicp_target.ply")).expect("target scan");
    let down = voxel_downsample(target.points(), 0.25).expect("downsample");
    let tree = KdTree::build(&down);
    let opts = CovarianceOptions::default();
    c.bench_function("read_binary_pcd_69k", |b| b.iter(|| read(black_box(&pcd)).expect("read")));
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        let mut g = c.benchmark_group(format!("threads_{threads}"));
        g.bench_function("voxel_downsample_0.25", |b| {
            b.iter(|| pool.install(|| voxel_downsample(black_box(target.points()), 0.25).expect("downsample")))
        });
        g.bench_function("kdtree_build", |b| b.iter(|| pool.install(|| KdTree::build(black_box(&down)))));
        g.bench_function("covariances_k20", |b| {
            b.iter(|| pool.install(|| estimate_covariances(black_box(&down), &tree, &opts).expect("covariances")))
        });
        g.finish();
    }
    let mut buf = Vec::with_capacity(20);
    c.bench_function("knn20_all_points_1_thread", |b| {
        b.iter(|| {
            let mut s = 0.0;
            for p in &down {
                tree.knn(p, 20, &mut buf);
                s += buf[buf.len() - 1].sq_dist;
            }
            s
        })
    });
    c.bench_function("nearest_all_points_1_thread", |b| {
        b.iter(|| down.iter().filter_map(|p| tree.nearest(&[p[0] + 0.05, p[1], p[2]], 1.0)).count())
    });
}

criterion_group!(benches, stages);
criterion_main!(benches);
