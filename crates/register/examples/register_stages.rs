//! Times storey-register on the real scan pair the way `shared/bench/small_gicp_peer.py`
//! times small_gicp (and `shared/bench/pcl_peer` PCL's NDT): per method, end to end
//! (filter + downsample + prepare + align) and alignment alone on prepared clouds, with
//! the error against `small_gicp_T_target_source.txt`. One JSON object; used by
//! `bench/register_vs_peers.sh`.
//!
//! `cargo run --release -p storey-register --example register_stages -- [--runs 15] [--threads 1,2] [--data DIR] [--only gicp,vgicp,ndt]`

use nalgebra::{Isometry3, Matrix4, Rotation3, Translation3, UnitQuaternion};
use std::time::Instant;
use storey_cloud::{Point, read, remove_invalid, voxel_downsample};
use storey_register::*;

fn median_min(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0])
}

fn time<T>(runs: usize, mut f: impl FnMut() -> T) -> ((f64, f64), T) {
    let mut out = f();
    let mut v = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t0 = Instant::now();
        out = std::hint::black_box(f());
        v.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    (median_min(v), out)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let runs: usize = arg("--runs").map_or(15, |s| s.parse().expect("--runs N"));
    let threads: Vec<usize> =
        arg("--threads").unwrap_or("1,2".into()).split(',').map(|s| s.parse().expect("--threads")).collect();
    let only = arg("--only").unwrap_or("gicp,vgicp,ndt".into());
    let dir =
        arg("--data").map(std::path::PathBuf::from).or_else(|| storey_testdata::dir("lidar")).expect("--data DIR");
    let raw = |f: &str| read(&dir.join(f)).expect("scan").into_points();
    let (target, source) = (raw("fast_gicp_251370668.pcd"), raw("fast_gicp_251371071.pcd"));
    let text = std::fs::read_to_string(dir.join("small_gicp_T_target_source.txt")).expect("ground truth");
    let v: Vec<f64> = text.split_whitespace().map(|s| s.parse().expect("number")).collect();
    let m = Matrix4::from_row_slice(&v);
    let gt = Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned())),
    );
    let clean = |p: &[Point], leaf: f32| {
        let c = remove_invalid(&storey_cloud::PointCloud::from_points(p.to_vec()), 0.0, f32::INFINITY);
        voxel_downsample(c.points(), leaf).expect("downsample")
    };
    let id = Isometry3::identity();
    let base = Settings::default();
    let mut by_threads = Vec::new();
    for &n in &threads {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().expect("pool");
        let mut parts = Vec::new();
        pool.install(|| {
            for (name, method, leaf, tleaf) in
                [("gicp", MethodKind::Gicp, 0.25, None), ("vgicp", MethodKind::Vgicp, 0.25, None), ("ndt", MethodKind::Ndt, 0.5, Some(0.25))]
            {
                if !only.split(',').any(|o| o == name) {
                    continue;
                }
                let s = Settings { method, downsample_m: leaf, target_downsample_m: tleaf, ..base };
                let (e2e, r) = time(runs, || register(&target, &source, &id, &s, &mut |_, _| {}).expect("register"));
                let (t, sp) = (clean(&target, tleaf.unwrap_or(leaf)), clean(&source, leaf));
                // Align alone, and (GICP, VGICP) without the fit measures, as small_gicp's align.
                let (align, no_fit) = match method {
                    MethodKind::Gicp => {
                        let (a, b) = (GaussianCloud::new(t, &s.covariance, "t").unwrap(), GaussianCloud::new(sp, &s.covariance, "s").unwrap());
                        let bare = GicpOptions { fit_measures: false, ..s.gicp };
                        (time(runs, || align_gicp(&a, &b, &id, &s.gicp).unwrap()).0, time(runs, || align_gicp(&a, &b, &id, &bare).unwrap()).0)
                    }
                    MethodKind::Vgicp => {
                        let a = GaussianVoxelMap::new(GaussianCloud::new(t, &s.covariance, "t").unwrap(), s.resolution_m).unwrap();
                        let b = GaussianCloud::new(sp, &s.covariance, "s").unwrap();
                        let bare = VgicpOptions { fit_measures: false, ..s.vgicp };
                        (time(runs, || align_vgicp(&a, &b, &id, &s.vgicp).unwrap()).0, time(runs, || align_vgicp(&a, &b, &id, &bare).unwrap()).0)
                    }
                    MethodKind::Ndt => {
                        let a = NdtMap::new(&t, &s.ndt_map).unwrap();
                        let t = time(runs, || align_ndt(&a, &sp, &id, &s.ndt).unwrap()).0;
                        (t, t)
                    }
                };
                let (et, er) = se3::pose_error(&gt, &r.transform);
                parts.push(format!(
                    "\"{name}\": {{\"end_to_end_ms\": {{\"median\": {:.4}, \"min\": {:.4}}}, \"align_only_ms\": {{\"median\": {:.4}, \"min\": {:.4}}}, \"align_no_fit_ms\": {{\"median\": {:.4}, \"min\": {:.4}}}, \"iterations\": {}, \"err_m\": {et:.5}, \"err_deg\": {:.4}}}",
                    e2e.0, e2e.1, align.0, align.1, no_fit.0, no_fit.1, r.iterations, er.to_degrees()
                ));
            }
        });
        by_threads.push(format!("\"{n}\": {{{}}}", parts.join(", ")));
    }
    println!("{{\"runs\": {runs}, \"by_threads\": {{{}}}}}", by_threads.join(", "));
}
