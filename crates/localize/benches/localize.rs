//! Per-scan localization time (`cargo bench -p storey-localize`), median and p99 with a
//! breakdown by stage, on 1 and 2 threads:
//! - simulated OS1-128 scans at 1024 columns (131,072 rays) driving along building A's
//!   corridor, against its survey map (made here in a temporary folder);
//! - the three real OS1-128 frames of `data/lidar-ouster` (when the data is there):
//!   localized against a map made of the first frame, one after the other.
#![allow(missing_docs)]

use nalgebra::Isometry3;
use storey_cloud::pose::planar;
use storey_localize::{FloorMap, Localizer, LocalizerOptions, ScanInput, StageTimes};
use storey_map::{Bundle, StackOptions};
use storey_sim::{BuildingSpec, LidarModel, Sim, SurveyOptions, survey};

fn pct(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() as f64 - 1.0) * q).round() as usize]
}

fn report(name: &str, times: &[StageTimes]) {
    let total: Vec<f64> = times.iter().map(|t| t.total()).collect();
    let mean = |f: fn(&StageTimes) -> f64| times.iter().map(f).sum::<f64>() / times.len() as f64;
    println!(
        "{name}: {} scans, median {:.1} ms, p99 {:.1} ms; mean by stage: preprocess {:.1}, odometry {:.1}, window {:.1}, registration {:.1}, recovery {:.1} ms",
        times.len(),
        pct(&total, 0.5),
        pct(&total, 0.99),
        mean(|t| t.preprocess),
        mean(|t| t.odometry),
        mean(|t| t.window),
        mean(|t| t.registration),
        mean(|t| t.recovery)
    );
}

fn simulated(threads: usize) {
    let dir = tempfile::tempdir().expect("temp dir");
    let spec = BuildingSpec::builtin("A").expect("A");
    survey(spec.clone(), dir.path(), &SurveyOptions::default(), &mut |_| {}).expect("survey");
    let mut bundle = Bundle::load(dir.path()).expect("bundle");
    bundle.build(&StackOptions::default(), 0.2).expect("stack");
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("truth.json")).expect("truth")).expect("json");
    let m: [[f64; 4]; 4] = serde_json::from_value(truth["floors"][0]["T_B_M"].clone()).expect("4x4");
    let yaw = m[1][0].atan2(m[0][0]);
    let t_b_m = planar(m[0][3], m[1][3], 0.0, yaw);
    let mut loc = Localizer::from_bundle(&bundle, LocalizerOptions::default()).expect("localizer");
    let mut sim = Sim::new(spec);
    sim.place_robot("1", [2.0, 6.0, 0.0]).expect("robot");
    let model = LidarModel::os1_128(1024);
    // Start from the true pose (initialisation is not what is timed).
    loc.set_floor(0, t_b_m.inverse() * planar(2.0, 6.0, model.mount_z, 0.0)).expect("floor");
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
    let mut times = Vec::new();
    let (mut rejected, mut lost, mut worst) = (0, 0, 0.0f64);
    sim.command(0.8, 0.0);
    for _ in 0..200 {
        let start = sim.robot.as_ref().map(|r| r.pose).unwrap_or_default();
        sim.step(0.1);
        let scan = sim.lidar_scan(&model).expect("scan");
        let est = pool.install(|| {
            loc.update(&ScanInput {
                stamp: scan.stamp,
                points: &scan.points,
                t: Some(&scan.t),
                odometry: None,
                gyro_z: None,
                twist: None,
            })
        });
        times.push(est.times);
        rejected += (!est.accepted) as usize;
        lost += est.lost as usize;
        let r = start;
        let truth = t_b_m.inverse() * planar(r[0], r[1], model.mount_z, r[2]);
        worst = worst.max((truth.translation.vector - est.pose.translation.vector).xy().norm());
        if std::env::var_os("BENCH_TRACE").is_some() {
            eprintln!(
                "truth {:?} est {:?} acc {} ov {:.2} rmse {:.3} {:?}",
                truth.translation.vector.xy(),
                est.pose.translation.vector.xy(),
                est.accepted,
                est.overlap,
                est.rmse_m,
                est.events
            );
        }
        if sim.robot.as_ref().is_some_and(|r| r.pose[0] > 21.0) {
            break;
        }
    }
    report(&format!("simulated OS1-128x1024, {threads} thread(s)"), &times);
    println!("  (rejected {rejected}, lost {lost}, worst error {worst:.3} m)");
}

/// The three real OS1-128 frames of `data/lidar-ouster`, if the data is there.
fn real_frames() -> Option<Vec<storey_cloud::PointCloud>> {
    let dir = storey_testdata::dir("lidar-ouster")?;
    Some((1795..=1797).map(|i| storey_cloud::read(&dir.join(format!("os1-128_00{i}.pcd"))).expect("frame")).collect())
}

fn real(threads: usize) {
    let Some(frames) = real_frames() else {
        println!("real OS1-128 frames: skipped (no data)");
        return;
    };
    let map = storey_cloud::voxel_downsample(frames[0].points(), 0.1).expect("map");
    let floors = vec![FloorMap { name: "scene".into(), points: map, t_b_m: Isometry3::identity() }];
    let o = LocalizerOptions { window_radius_m: 60.0, max_range_m: 60.0, ..LocalizerOptions::default() };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
    let mut times = Vec::new();
    for _ in 0..10 {
        let mut loc = Localizer::new(floors.clone(), o.clone()).expect("localizer");
        loc.set_floor(0, Isometry3::identity()).expect("floor");
        for (k, f) in frames.iter().enumerate() {
            let est = pool.install(|| {
                loc.update(&ScanInput {
                    stamp: k as f64 * 0.1,
                    points: f.points(),
                    t: f.field_f32("t"),
                    odometry: None,
                    gyro_z: None,
                    twist: None,
                })
            });
            if k > 0 {
                times.push(est.times);
            }
        }
    }
    report(&format!("real OS1-128 frames 1796-1797, {threads} thread(s)"), &times);
}

/// The localizer's NDT odometry alone (`ndt_odometry`: both frames voxelised at 0.5 m, the
/// 1 m grid with one coarse layer, align) between consecutive real frames.
fn odometry(threads: usize) {
    let Some(frames) = real_frames() else { return };
    let frames: Vec<Vec<[f32; 3]>> =
        frames.iter().map(|c| storey_cloud::remove_invalid(c, 1.0, f32::INFINITY).into_points()).collect();
    let n = storey_cloud::voxel_downsample(&frames[1], 0.5).expect("voxel").len();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
    let mut ms = Vec::new();
    for _ in 0..10 {
        for k in 0..2 {
            let t = std::time::Instant::now();
            let r = pool.install(|| {
                storey_localize::ndt_odometry(&frames[k], &frames[k + 1], &Isometry3::identity(), 0.5, 1.0)
            });
            ms.push(t.elapsed().as_secs_f64() * 1e3);
            assert!(r.expect("odometry").converged);
        }
    }
    let times = |v: &[f64]| format!("median {:.1} ms, p99 {:.1} ms", pct(v, 0.5), pct(v, 0.99));
    println!("NDT odometry on real frames ({n} points at 0.5 m), {threads} thread(s): {}", times(&ms));
    // Streaming (NdtOdometry): per scan one voxelisation, the registration onto the previous
    // grid from the constant-velocity prediction, and the scan's own grid meanwhile. Of the
    // two steps per pass the first starts from identity (no velocity yet), the second from
    // the prediction (every step after the first in a stream).
    let (mut per_scan, mut first, mut predicted, mut voxel) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for _ in 0..10 {
        let mut odo = storey_localize::NdtOdometry::new(
            storey_localize::odometry_map_options(1.0),
            storey_localize::odometry_options(),
        );
        for (k, f) in frames.iter().enumerate() {
            let t = std::time::Instant::now();
            let (r, v) = pool.install(|| {
                let scan = storey_cloud::voxel_downsample(f, 0.5).expect("voxel");
                let v = t.elapsed().as_secs_f64() * 1e3;
                (odo.push(&scan, None, None).expect("odometry"), v)
            });
            let total = t.elapsed().as_secs_f64() * 1e3;
            if k > 0 {
                per_scan.push(total);
                voxel.push(v);
                if k == 1 { &mut first } else { &mut predicted }.push(total - v);
                assert!(r.expect("a previous grid").converged);
            }
        }
    }
    println!(
        "NDT odometry streamed (voxelise + register + next grid per scan), {threads} thread(s): {}",
        times(&per_scan)
    );
    println!(
        "  of which voxelising the frame {:.1} ms; per 0.5 m scan (register + next grid): first step from identity {:.1} ms, predicted steps {:.1} ms (medians)",
        pct(&voxel, 0.5),
        pct(&first, 0.5),
        pct(&predicted, 0.5)
    );
}

fn main() {
    for threads in [1, 2] {
        simulated(threads);
        real(threads);
        odometry(threads);
    }
}
