//! Floor stacking (eq. 1) on floors made from a real scan (shared/data/lidar) moved by
//! known rigid motions and vertical offsets: every T_B←M_k recovered within 5 cm / 0.5°,
//! and a floor whose shared area is garbage gets a warning.

use nalgebra::{Isometry3, Point3, Vector3};
use storey_cloud::{Point, read, remove_invalid};
use storey_map::*;

fn scan() -> Option<Vec<Point>> {
    let p = storey_testdata::file("lidar", "fast_gicp_251370668.pcd")?;
    Some(remove_invalid(&read(&p).unwrap(), 0.0, f32::INFINITY).into_points())
}

/// The floor's map in its own frame: the building-frame points seen through `t_b_m⁻¹`
/// (heights are kept relative to the floor: the z of `t_b_m` is the floor height).
fn floor_from(points: &[Point], t_b_m: &Isometry3<f64>) -> Vec<Point> {
    let inv = t_b_m.inverse();
    points
        .iter()
        .map(|p| {
            let q = inv * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64 + t_b_m.translation.vector.z);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect()
}

#[test]
fn stacked_floors_recover_their_transforms() {
    let Some(base) = scan() else { return };
    let truth = [
        Isometry3::new(Vector3::new(0.0, 0.0, 0.0), Vector3::zeros()),
        Isometry3::new(Vector3::new(0.35, -0.2, 3.6), Vector3::new(0.0, 0.0, 4f64.to_radians())),
        Isometry3::new(Vector3::new(-0.3, 0.25, 7.2), Vector3::new(0.0, 0.0, -6f64.to_radians())),
    ];
    // Shared area: a 30 m box around the scanner, in each floor's own frame.
    let region: Region = [-15.0, -15.0, -3.0, 15.0, 15.0, 3.0];
    let floors: Vec<FloorInput> = truth
        .iter()
        .enumerate()
        .map(|(k, t)| FloorInput {
            name: format!("{}", k + 1),
            cloud: floor_from(&base, t),
            z_bias_m: t.translation.vector.z,
            shared: vec![region],
            guess: None,
            anchors: Vec::new(),
        })
        .collect();
    let out = stack_floors(&floors, &StackOptions::default()).unwrap();
    for (s, t) in out.iter().zip(&truth) {
        let d = t.inverse() * s.t_b_m;
        let (et, er) = (d.translation.vector.norm(), d.rotation.angle().to_degrees());
        eprintln!("floor {}: {et:.4} m {er:.3} deg, score {:.4}, {} shared points", s.name, s.score, s.overlap_points);
        assert!(et < 0.05 && er < 0.5, "floor {}: {et} m {er} deg", s.name);
        assert!(s.warning.is_none(), "{:?}", s.warning);
    }
    // A floor whose shared area holds garbage: a warning, not a silent transform.
    let mut bad = floors.clone();
    let mut s = 1u64;
    bad[2].cloud = (0..20_000)
        .map(|_| {
            let mut r = || {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((s >> 33) as f32 / (1u64 << 31) as f32 - 0.5) * 30.0
            };
            [r(), r(), r() * 0.2]
        })
        .collect();
    let out = stack_floors(&bad, &StackOptions::default()).unwrap();
    assert!(out[1].warning.is_none());
    assert!(out[2].warning.is_some(), "garbage overlap must warn: score {}", out[2].score);
    let merged = merge(&floors, &stack_floors(&floors, &StackOptions::default()).unwrap(), 0.5).unwrap();
    assert!(!merged.is_empty());
}
