//! Times storey-cloud's stages on the real scan pair, as `shared/bench/small_gicp_peer.py`
//! times small_gicp's: voxel downsampling of the raw target (0.25 m), KD-tree build and
//! covariance estimation (k = 20) on the downsampled target. Prints one JSON object with
//! the median and minimum of each stage per thread count. Used by
//! `bench/cloud_vs_small_gicp.sh`.
//!
//! `cargo run --release -p storey-cloud --example cloud_stages -- [--runs 15] [--threads 1,2] [--data DIR]`

use std::time::Instant;
use storey_cloud::{CovarianceOptions, KdTree, estimate_covariances, read, voxel_downsample};

/// `{"median": .., "min": ..}` of timings in milliseconds.
fn stats(mut v: Vec<f64>) -> String {
    v.sort_by(f64::total_cmp);
    format!("{{\"median\": {:.4}, \"min\": {:.4}}}", v[v.len() / 2], v[0])
}

fn time<T>(runs: usize, mut f: impl FnMut() -> T) -> (String, T) {
    let mut times = Vec::with_capacity(runs);
    let mut out = f();
    for _ in 0..runs {
        let t0 = Instant::now();
        out = std::hint::black_box(f());
        times.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    (stats(times), out)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let runs: usize = arg("--runs").map_or(15, |s| s.parse().expect("--runs N"));
    let threads: Vec<usize> =
        arg("--threads").unwrap_or("1,2".into()).split(',').map(|s| s.parse().expect("--threads 1,2")).collect();
    let dir = arg("--data")
        .map(std::path::PathBuf::from)
        .or_else(|| storey_testdata::dir("lidar"))
        .expect("no data: pass --data DIR (shared/data/lidar)");
    let target = read(&dir.join("small_gicp_target.ply")).expect("read target");
    let mut parts = Vec::new();
    for &n in &threads {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().expect("thread pool");
        pool.install(|| {
            let (ds, down) = time(runs, || voxel_downsample(target.points(), 0.25).expect("downsample"));
            let (kd, tree) = time(runs, || KdTree::build(&down));
            let opts = CovarianceOptions::default();
            let (cov, _) = time(runs, || estimate_covariances(&down, &tree, &opts).expect("covariances"));
            parts.push(format!(
                "\"{n}\": {{\"downsampled_points\": {}, \"downsample_ms\": {ds}, \"kdtree_ms\": {kd}, \"covariances_ms\": {cov}}}",
                down.len()
            ));
        });
    }
    println!("{{\"points\": {}, \"runs\": {runs}, \"by_threads\": {{{}}}}}", target.len(), parts.join(", "));
}
