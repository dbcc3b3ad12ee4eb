//! Degenerate input: an error or a degenerate flag, never a panic or NaN.

use nalgebra::{Isometry3, Vector3};
use storey_register::*;

fn plane() -> Vec<[f32; 3]> {
    (0..60).flat_map(|i| (0..60).map(move |j| [i as f32 * 0.1, j as f32 * 0.1, 0.5])).collect()
}

fn all_methods() -> [MethodKind; 3] {
    [MethodKind::Gicp, MethodKind::Vgicp, MethodKind::Ndt]
}

fn run(t: &[[f32; 3]], s: &[[f32; 3]], method: MethodKind) -> Result<Registration> {
    let settings = Settings { method, downsample_m: 0.0, ..Default::default() };
    register(t, s, &Isometry3::new(Vector3::new(0.05, 0.02, 0.01), Vector3::zeros()), &settings, &mut |_, _| {})
}

fn finite(r: &Registration) -> bool {
    r.transform.translation.vector.iter().all(|v| v.is_finite())
        && r.transform.rotation.coords.iter().all(|v| v.is_finite())
}

#[test]
fn a_single_plane_is_flagged_degenerate() {
    let p = plane();
    for m in all_methods() {
        match run(&p, &p, m) {
            Ok(r) => {
                assert!(finite(&r), "{m:?}");
                assert!(r.degenerate, "{m:?}: a plane leaves in-plane motion unconstrained: {r:?}");
                // The constrained direction (along the normal) is still solved.
                assert!(r.transform.translation.vector.z.abs() < 1e-3, "{m:?}");
            }
            Err(e) => panic!("{m:?}: a plane is a valid (degenerate) input, got {e}"),
        }
    }
}

#[test]
fn a_line_empty_clouds_and_too_few_points() {
    let line: Vec<[f32; 3]> = (0..200).map(|i| [i as f32 * 0.05, 0.0, 0.0]).collect();
    for m in all_methods() {
        if let Ok(r) = run(&line, &line, m) {
            assert!(finite(&r) && r.degenerate, "{m:?}: {r:?}");
        }
        assert!(matches!(run(&[], &line, m), Err(Error::Empty("target") | Error::Cloud { .. })), "{m:?}");
        assert!(run(&line, &[], m).is_err(), "{m:?}");
        let nan = [[f32::NAN; 3]; 30];
        assert!(run(&nan, &line, m).is_err(), "{m:?}");
        assert!(run(&line[..5], &line[..5], m).is_err(), "{m:?}: 5 points, k = 10 or 6 per cell");
    }
    let far: Vec<[f32; 3]> = plane().iter().map(|p| [p[0] + 100.0, p[1], p[2]]).collect();
    // A plane on a voxel boundary must not lose its correspondences either.
    let low: Vec<[f32; 3]> = plane().iter().map(|p| [p[0], p[1], 0.0]).collect();
    assert!(run(&low, &low, MethodKind::Vgicp).is_ok());
    assert!(matches!(run(&plane(), &far, MethodKind::Gicp), Err(Error::NoCorrespondences { .. })));
    let bad = Isometry3::new(Vector3::new(f64::NAN, 0.0, 0.0), Vector3::zeros());
    let s = Settings { method: MethodKind::Gicp, downsample_m: 0.0, ..Default::default() };
    assert!(matches!(register(&plane(), &plane(), &bad, &s, &mut |_, _| {}), Err(Error::NonFiniteGuess)));
}
