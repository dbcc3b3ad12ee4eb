//! The localizer's odometry and deskew on the three real Ouster OS1-128 frames of
//! `data/lidar-ouster` (a platform moving ~2.5 m/s): NDT odometry between consecutive
//! frames agrees with small_gicp's GICP (README: 0.229 m / 0.23° and 0.269 m / 0.12°) within
//! 3 cm / 0.3° per step; deskewing with the per-point `t` runs and changes the step by
//! little (the README's check: under 1 mm for GICP).

use nalgebra::{Isometry3, Vector3};
use storey_cloud::PointCloud;
use storey_localize::{
    FloorMap, Localizer, LocalizerOptions, NdtOdometry, ScanInput, Twist, deskew, ndt_odometry, odometry_map_options,
    odometry_options,
};

fn frames() -> Option<Vec<PointCloud>> {
    let dir = storey_testdata::dir("lidar-ouster")?;
    Some((1795..=1797).map(|i| storey_cloud::read(&dir.join(format!("os1-128_00{i}.pcd"))).expect("frame")).collect())
}

fn times(c: &PointCloud) -> &[f32] {
    c.field_f32("t").expect("a t field")
}

/// Points beyond 1 m (the README's check drops nearer ones).
fn usable(c: &PointCloud) -> (Vec<[f32; 3]>, Vec<f32>) {
    let t = times(c);
    c.points()
        .iter()
        .zip(t.iter().copied())
        .filter(|(p, _)| p[0] * p[0] + p[1] * p[1] + p[2] * p[2] > 1.0)
        .map(|(p, t)| (*p, t))
        .unzip()
}

const REFERENCE: [(f64, f64, f64, f64); 2] = [(0.2285, 0.0045, 0.0060, 0.23), (0.2688, 0.0080, -0.0032, 0.12)];

#[test]
fn ndt_odometry_agrees_with_small_gicp_on_real_frames() {
    let Some(f) = frames() else { return };
    for (k, reference) in REFERENCE.iter().enumerate() {
        let (prev, _) = usable(&f[k]);
        let (cur, _) = usable(&f[k + 1]);
        let r = ndt_odometry(&prev, &cur, &Isometry3::identity(), 0.5, 1.0).expect("odometry");
        let t = r.transform.translation.vector;
        let dt = (t - Vector3::new(reference.0, reference.1, reference.2)).norm();
        let dr = (r.transform.rotation.angle().to_degrees() - reference.3).abs();
        eprintln!(
            "step {k}: {t:?}, {:.3}° (small_gicp {reference:?}): off {dt:.4} m, {dr:.3}°",
            r.transform.rotation.angle().to_degrees()
        );
        assert!(r.converged, "step {k} did not converge");
        assert!(dt < 0.03 && dr < 0.3, "step {k}: {dt:.4} m / {dr:.3}° from small_gicp");
    }
}

/// The streaming odometry: the first frame gives no step, the second is registered from
/// identity, the third from the second's step (constant velocity); both agree with
/// small_gicp as the stand-alone step does. Without a previous grid there is no step.
#[test]
fn streaming_odometry_agrees_with_small_gicp_on_real_frames() {
    let Some(f) = frames() else { return };
    let mut odo = NdtOdometry::new(odometry_map_options(1.0), odometry_options());
    let scans: Vec<Vec<[f32; 3]>> =
        f.iter().map(|c| storey_cloud::voxel_downsample(&usable(c).0, 0.5).expect("voxel")).collect();
    assert!(odo.push(&scans[0], None, None).expect("first").is_none() && odo.has_previous());
    for (k, reference) in REFERENCE.iter().enumerate() {
        let r = odo.push(&scans[k + 1], None, None).expect("step").expect("a previous grid");
        let t = r.transform.translation.vector;
        let dt = (t - Vector3::new(reference.0, reference.1, reference.2)).norm();
        let dr = (r.transform.rotation.angle().to_degrees() - reference.3).abs();
        eprintln!("streamed step {k}: {dt:.4} m, {dr:.3}° from small_gicp, {} iterations", r.iterations);
        assert!(r.converged && dt < 0.03 && dr < 0.3, "step {k}: {dt:.4} m / {dr:.3}° from small_gicp");
        // No fitness tree on the odometry grid: the fit measures are not taken.
        assert!(r.fitness.is_nan() && r.overlap.is_nan());
    }
    odo.reset();
    assert!(!odo.has_previous() && odo.push(&scans[0], None, None).expect("after reset").is_none());
    // A restart from a scan: its grid is the next target, and the velocity is forgotten.
    odo.restart(&scans[1]);
    let r = odo.push(&scans[2], None, None).expect("after restart").expect("a grid");
    let dt = (r.transform.translation.vector - Vector3::new(REFERENCE[1].0, REFERENCE[1].1, REFERENCE[1].2)).norm();
    assert!(r.converged && dt < 0.03, "after restart, from identity: {dt:.4} m from small_gicp");
}

#[test]
fn deskewing_real_frames_runs_and_keeps_the_step() {
    let Some(f) = frames() else { return };
    // Constant velocity of the platform (README: ~2.49 m/s along +x).
    let twist = Twist { v: Vector3::new(2.49, 0.0, 0.0), w: Vector3::zeros() };
    let (p0, t0) = usable(&f[0]);
    let (p1, t1) = usable(&f[1]);
    let (d0, ok0) = deskew(&p0, &t0, &twist, 0.05);
    let (d1, ok1) = deskew(&p1, &t1, &twist, 0.05);
    assert!(ok0 && ok1);
    assert_eq!(d0.len(), p0.len());
    // A point fired at t moved by v (t - 0.05): check one early and one late point.
    for (i, (p, q)) in p0.iter().zip(&d0).enumerate().step_by(20_000) {
        let expect = 2.49 * (t0[i] as f64 - 0.05);
        assert!(((q[0] - p[0]) as f64 - expect).abs() < 1e-3, "point {i}: moved {} not {expect}", q[0] - p[0]);
    }
    let raw = ndt_odometry(&p0, &p1, &Isometry3::identity(), 0.5, 1.0).expect("raw");
    let fixed = ndt_odometry(&d0, &d1, &Isometry3::identity(), 0.5, 1.0).expect("deskewed");
    let change = (raw.transform.translation.vector - fixed.transform.translation.vector).norm();
    assert!(change < 0.02, "deskewing moved the step by {change:.4} m");
}

/// The localizer on the three frames, against a map of the first: with wheel odometry
/// 20 % short and with none at all it still follows small_gicp's motion, so it registered
/// the frames (odometry that sums to the expected motion, as this test used to feed, would
/// pass a localizer that never registered).
#[test]
fn the_localizer_tracks_the_real_frames_on_a_map_of_the_first() {
    let Some(f) = frames() else { return };
    // The map: frame 1795 deskewed to its sweep start (2.49 m/s, README), as a survey's
    // SLAM would have it.
    let twist = Twist { v: Vector3::new(2.49, 0.0, 0.0), w: Vector3::zeros() };
    let (first, _) = deskew(f[0].points(), times(&f[0]), &twist, 0.0);
    let map = storey_cloud::voxel_downsample(&first, 0.1).expect("map");
    let floors = vec![FloorMap { name: "scene".into(), points: map, t_b_m: Isometry3::identity() }];
    let o = LocalizerOptions { window_radius_m: 60.0, max_range_m: 60.0, ..LocalizerOptions::default() };
    for odometry_m in [Some(0.2), None] {
        let mut loc = Localizer::new(floors.clone(), o.clone()).expect("localizer");
        loc.set_floor(0, Isometry3::identity()).expect("floor");
        let mut x = Vec::new();
        for (k, c) in f.iter().enumerate() {
            let odometry = odometry_m.map(|m| Isometry3::translation(m, 0.0, 0.0));
            let e = loc.update(&ScanInput {
                stamp: k as f64 * 0.1,
                points: c.points(),
                t: Some(times(c)),
                odometry,
                gyro_z: None,
                twist: None,
            });
            assert!(e.accepted, "odometry {odometry_m:?}, frame {k}: {:?}", e.events);
            x.push(e.pose.translation.vector.x);
        }
        eprintln!("odometry {odometry_m:?}: x {x:?}");
        // The last step is small_gicp's (README: 0.2688 m), whatever the wheels said.
        assert!((x[2] - x[1] - REFERENCE[1].0).abs() < 0.03, "odometry {odometry_m:?}: step {:.3}", x[2] - x[1]);
        if odometry_m.is_some() {
            // Both steps (README: 0.497 m in all), not the wheels' 0.4 m.
            assert!((x[2] - x[0] - 0.497).abs() < 0.05, "travelled {:.3} m", x[2] - x[0]);
        }
    }
}
