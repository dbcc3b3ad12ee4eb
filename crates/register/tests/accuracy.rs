//! Accuracy on the real scan pair of `shared/data/lidar` against its reference transform
//! (README: ~3 cm / 0.5° is the meaningful bound), and on exactly known synthetic motions.

use nalgebra::{Isometry3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use storey_cloud::{Point, read, remove_invalid, voxel_downsample};
use storey_register::*;

const MAX_T: f64 = 0.05;
const MAX_R_DEG: f64 = 0.5;

fn load() -> Option<(Vec<Point>, Vec<Point>, Isometry3<f64>)> {
    let dir = storey_testdata::dir("lidar")?;
    let pts = |f: &str| remove_invalid(&read(&dir.join(f)).unwrap(), 0.0, f32::INFINITY).into_points();
    let text = std::fs::read_to_string(dir.join("small_gicp_T_target_source.txt")).unwrap();
    let v: Vec<f64> = text.split_whitespace().map(|s| s.parse().unwrap()).collect();
    let m = Matrix4::from_row_slice(&v);
    let rot = Rotation3::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned());
    let gt = Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&rot),
    );
    Some((pts("fast_gicp_251370668.pcd"), pts("fast_gicp_251371071.pcd"), gt))
}

/// Seeded perturbations: up to 0.5 m and 10° about a random axis.
fn perturbations(n: usize) -> Vec<Isometry3<f64>> {
    let mut s = 0x5eed_u64;
    let mut r = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    (0..n)
        .map(|_| {
            let t = Vector3::new(r(), r(), r()).normalize() * 0.5 * r().abs();
            let axis = Vector3::new(r(), r(), r()).normalize();
            Isometry3::new(t, axis * 10f64.to_radians() * r().abs())
        })
        .collect()
}

/// Seeded uniform noise in ±5 mm.
fn noise(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.01
    }
}

/// `points` as a scanner moved by `motion` sees them, plus noise:
/// p_target = motion · p_source  ⇒  p_source = motion⁻¹ · p_target.
fn moved(points: &[Point], motion: &Isometry3<f64>, noise: &mut impl FnMut() -> f64) -> Vec<Point> {
    let inv = motion.inverse();
    points
        .iter()
        .map(|p| {
            let q = inv * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            [(q.x + noise()) as f32, (q.y + noise()) as f32, (q.z + noise()) as f32]
        })
        .collect()
}

/// Prepares both clouds and aligns from a guess.
type AlignFn<'a> = dyn Fn(&[Point], &[Point], &Isometry3<f64>) -> Registration + 'a;

/// Every method: prepared once, aligned from identity and 20 perturbed guesses, forwards
/// and inverse.
fn check_method(method: MethodKind, target_leaf: f32, source_leaf: f32, ndt: NdtOptions) {
    let Some((target, source, gt)) = load() else { return };
    let cov = Settings::default().covariance;
    let (t, s) = (voxel_downsample(&target, target_leaf).unwrap(), voxel_downsample(&source, source_leaf).unwrap());
    let align: Box<AlignFn<'_>> = match method {
        MethodKind::Gicp => Box::new(|t: &[Point], s: &[Point], g: &Isometry3<f64>| {
            let (t, s) = (
                GaussianCloud::new(t.to_vec(), &cov, "t").unwrap(),
                GaussianCloud::new(s.to_vec(), &cov, "s").unwrap(),
            );
            align_gicp(&t, &s, g, &GicpOptions::default()).unwrap()
        }),
        MethodKind::Vgicp => Box::new(|t: &[Point], s: &[Point], g: &Isometry3<f64>| {
            let t = GaussianVoxelMap::new(GaussianCloud::new(t.to_vec(), &cov, "t").unwrap(), 1.0).unwrap();
            let s = GaussianCloud::new(s.to_vec(), &cov, "s").unwrap();
            align_vgicp(&t, &s, g, &VgicpOptions::default()).unwrap()
        }),
        MethodKind::Ndt => Box::new(|t: &[Point], s: &[Point], g: &Isometry3<f64>| {
            let map = NdtMap::new(t, &NdtMapOptions::default()).unwrap();
            align_ndt(&map, s, g, &ndt).unwrap()
        }),
    };
    let mut guesses = vec![Isometry3::identity()];
    guesses.extend(perturbations(20).iter().map(|p| gt * p));
    let mut worst = (0f64, 0f64);
    for (k, g) in guesses.iter().enumerate() {
        for inverse in [false, false, true] {
            let (r, want) = if inverse { (align(&s, &t, &g.inverse()), gt.inverse()) } else { (align(&t, &s, g), gt) };
            let (et, er) = se3::pose_error(&want, &r.transform);
            worst = (worst.0.max(et), worst.1.max(er.to_degrees()));
            assert!(
                et < MAX_T && er.to_degrees() < MAX_R_DEG,
                "{method:?} guess {k} inverse {inverse}: {et:.4} m {:.3} deg, {} iterations, converged {}",
                er.to_degrees(),
                r.iterations,
                r.converged
            );
            assert!(r.converged && !r.degenerate, "{method:?} guess {k}: {r:?}");
            if inverse {
                break;
            }
        }
    }
    eprintln!(
        "{method:?} (NDT thinning {}): worst of 21 guesses x (forwards, inverse): {:.4} m, {:.3} deg",
        ndt.coarse_thinning, worst.0, worst.1
    );
}

#[test]
fn gicp_recovers_the_reference() {
    check_method(MethodKind::Gicp, 0.25, 0.25, NdtOptions::default());
}

#[test]
fn vgicp_recovers_the_reference() {
    check_method(MethodKind::Vgicp, 0.25, 0.25, NdtOptions::default());
}

#[test]
fn ndt_recovers_the_reference() {
    check_method(MethodKind::Ndt, 0.25, 0.5, NdtOptions::default());
}

/// The pipeline's NDT: coarse layers score a thinned source.
#[test]
fn ndt_on_thinned_coarse_layers_recovers_the_reference() {
    let ndt = Settings::default().ndt;
    assert!(ndt.coarse_thinning > 0.0);
    check_method(MethodKind::Ndt, 0.25, 0.5, ndt);
}

/// A real scan moved by an exactly known motion, with 5 mm noise: recovered within 1 cm / 0.1°.
#[test]
fn known_motion_is_recovered_exactly() {
    let Some((target, _, _)) = load() else { return };
    let motion = Isometry3::new(Vector3::new(0.31, -0.12, 0.04), Vector3::new(0.01, -0.02, 0.09));
    let source = moved(&target, &motion, &mut noise(7));
    for (method, leaf, target_leaf) in
        [(MethodKind::Gicp, 0.25, None), (MethodKind::Vgicp, 0.25, None), (MethodKind::Ndt, 0.5, Some(0.25))]
    {
        let settings = Settings { method, downsample_m: leaf, target_downsample_m: target_leaf, ..Default::default() };
        let r = register(&target, &source, &Isometry3::identity(), &settings, &mut |_, _| {}).unwrap();
        let (et, er) = se3::pose_error(&motion, &r.transform);
        eprintln!("{method:?} synthetic: {et:.5} m, {:.4} deg", er.to_degrees());
        assert!(et < 0.01 && er.to_degrees() < 0.1, "{method:?}: {et} m {} deg", er.to_degrees());
    }
}

/// `planar` (floors stacked on each other are level): a motion in x, y, z and yaw is
/// recovered by each method with roll and pitch exactly the start's (0); a motion with a
/// 2° roll keeps that roll unrecovered, where the full 6 DoF recovers it.
#[test]
fn planar_registration_moves_in_x_y_z_and_yaw_only() {
    let Some((target, _, _)) = load() else { return };
    let level = Isometry3::new(Vector3::new(0.31, -0.12, 0.04), Vector3::new(0.0, 0.0, 0.09));
    let tilted = Isometry3::new(Vector3::new(0.31, -0.12, 0.04), Vector3::new(2f64.to_radians(), 0.0, 0.09));
    for (method, leaf, target_leaf) in
        [(MethodKind::Gicp, 0.25, None), (MethodKind::Vgicp, 0.25, None), (MethodKind::Ndt, 0.5, Some(0.25))]
    {
        let mut settings =
            Settings { method, downsample_m: leaf, target_downsample_m: target_leaf, ..Default::default() };
        settings.gicp.optimizer.planar = true;
        settings.vgicp.optimizer.planar = true;
        settings.ndt.optimizer.planar = true;
        let source = moved(&target, &level, &mut noise(7));
        let r = register(&target, &source, &Isometry3::identity(), &settings, &mut |_, _| {}).unwrap();
        let (et, er) = se3::pose_error(&level, &r.transform);
        let axis = r.transform.rotation.scaled_axis();
        eprintln!("{method:?} planar: {et:.5} m, {:.4} deg, axis {axis:?}", er.to_degrees());
        assert!(et < 0.01 && er.to_degrees() < 0.1, "{method:?}: {et} m {} deg", er.to_degrees());
        assert!(axis.x == 0.0 && axis.y == 0.0, "{method:?}: roll and pitch moved: {axis:?}");
        let source = moved(&target, &tilted, &mut noise(7));
        let r = register(&target, &source, &Isometry3::identity(), &settings, &mut |_, _| {}).unwrap();
        let axis = r.transform.rotation.scaled_axis();
        assert!(axis.x == 0.0 && axis.y == 0.0, "{method:?}: roll and pitch moved: {axis:?}");
        let (_, er) = se3::pose_error(&tilted, &r.transform);
        assert!(er.to_degrees() > 1.9, "{method:?}: the held roll is 2° off, not {} deg", er.to_degrees());
        settings.gicp.optimizer.planar = false;
        settings.vgicp.optimizer.planar = false;
        settings.ndt.optimizer.planar = false;
        let r = register(&target, &source, &Isometry3::identity(), &settings, &mut |_, _| {}).unwrap();
        let (et, er) = se3::pose_error(&tilted, &r.transform);
        assert!(et < 0.01 && er.to_degrees() < 0.1, "{method:?} in 6 DoF: {et} m {} deg", er.to_degrees());
    }
}

/// Parallel and serial reductions agree (the serial order is the reference).
#[test]
fn parallel_matches_serial() {
    let Some((target, source, _)) = load() else { return };
    for method in [MethodKind::Gicp, MethodKind::Vgicp, MethodKind::Ndt] {
        let mut s = Settings { method, ..Default::default() };
        let a = register(&target, &source, &Isometry3::identity(), &s, &mut |_, _| {}).unwrap();
        s.gicp.optimizer.parallel = false;
        s.vgicp.optimizer.parallel = false;
        s.ndt.optimizer.parallel = false;
        let b = register(&target, &source, &Isometry3::identity(), &s, &mut |_, _| {}).unwrap();
        let (et, er) = se3::pose_error(&a.transform, &b.transform);
        assert!(et < 1e-6 && er < 1e-7, "{method:?}: {et} {er}");
        assert_eq!(a.iterations, b.iterations);
    }
}

/// Without the fit measures GICP and VGICP give the same estimate, and NaN for the fit.
#[test]
fn fit_measures_off_change_only_the_fit() {
    let Some((target, source, _)) = load() else { return };
    let cov = Settings::default().covariance;
    let (t, s) = (voxel_downsample(&target, 0.25).unwrap(), voxel_downsample(&source, 0.25).unwrap());
    let (t, s) = (GaussianCloud::new(t, &cov, "t").unwrap(), GaussianCloud::new(s, &cov, "s").unwrap());
    let id = Isometry3::identity();
    let with = align_gicp(&t, &s, &id, &GicpOptions::default()).unwrap();
    let without = align_gicp(&t, &s, &id, &GicpOptions { fit_measures: false, ..Default::default() }).unwrap();
    assert_eq!(with.transform, without.transform);
    assert!(with.fitness.is_finite() && without.fitness.is_nan() && without.overlap.is_nan());
    let tree = t.tree.clone();
    let map = GaussianVoxelMap::new(t, 1.0).unwrap();
    let with = align_vgicp(&map, &s, &id, &VgicpOptions::default()).unwrap();
    let without = align_vgicp(&map, &s, &id, &VgicpOptions { fit_measures: false, ..Default::default() }).unwrap();
    assert_eq!(with.transform, without.transform);
    assert!(with.overlap > 0.5 && without.inlier_rmse_m.is_nan());
    // The voxel map answers the fit's nearest neighbours from its bucket grid: the same
    // figures as the plain KD-tree, to the bit.
    let (f, o) = storey_register::fitness(&tree, &s.points, &with.transform, 1.0);
    assert_eq!((with.fitness, with.overlap), (f, o));
    // ... also where many points are far from the target (a wrong pose, 3 m off).
    let off = Isometry3::translation(3.0, 0.0, 0.0) * with.transform;
    let far = align_vgicp(
        &map,
        &s,
        &off,
        &VgicpOptions { optimizer: OptimizerOptions { max_iterations: 1, ..Default::default() }, ..Default::default() },
    )
    .unwrap();
    let (f, o) = storey_register::fitness(&tree, &s.points, &far.transform, 1.0);
    assert!(far.overlap < with.overlap);
    assert_eq!((far.fitness, far.overlap), (f, o));
}

/// NDT's basin beyond the 20 starts above: 150 more seeded starts perturbed up to 0.5 m /
/// 10° (forwards and inverse) on the real pair, and the target scan moved by 150 known
/// motions as large (5 mm noise, the register pipeline): all within the bounds. Without
/// the re-sweep (`NdtOptions::resweep_deg` 0) some of the known motions end in a local
/// minimum (3 of 151 in a harness run; the test checks that too).
#[test]
fn ndt_basin_holds_on_many_starts() {
    let Some((target, source, gt)) = load() else { return };
    let (t, s) = (voxel_downsample(&target, 0.25).unwrap(), voxel_downsample(&source, 0.5).unwrap());
    let (forward, inverse) =
        (NdtMap::new(&t, &NdtMapOptions::default()).unwrap(), NdtMap::new(&s, &NdtMapOptions::default()).unwrap());
    let failures = |ndt: NdtOptions| {
        let mut failed = Vec::new();
        let ok = |r: &Registration, want: &Isometry3<f64>| {
            let (et, er) = se3::pose_error(want, &r.transform);
            (et < MAX_T && er.to_degrees() < MAX_R_DEG && r.converged, format!("{et:.3} m {:.2}°", er.to_degrees()))
        };
        let starts = perturbations(320);
        for (k, p) in starts.iter().enumerate().skip(20).take(150) {
            let g = gt * p;
            for (map, src, guess, want) in [(&forward, &s, g, gt), (&inverse, &t, g.inverse(), gt.inverse())] {
                let (good, what) = ok(&align_ndt(map, src, &guess, &ndt).unwrap(), &want);
                if !good {
                    failed.push(format!("start {k}: {what}"));
                }
            }
        }
        // Known motions: the target scan moved by the remaining perturbations.
        let mut noise = noise(7);
        let settings = Settings {
            method: MethodKind::Ndt,
            downsample_m: 0.5,
            target_downsample_m: Some(0.25),
            ndt,
            ..Default::default()
        };
        for (k, motion) in starts.iter().enumerate().skip(170) {
            let source = moved(&target, motion, &mut noise);
            let r = register(&target, &source, &Isometry3::identity(), &settings, &mut |_, _| {}).unwrap();
            let (good, what) = ok(&r, motion);
            if !good {
                failed.push(format!("motion {k}: {what}"));
            }
        }
        failed
    };
    let failed = failures(Settings::default().ndt);
    assert!(failed.is_empty(), "{} of 450 failed: {failed:?}", failed.len());
    let without = failures(NdtOptions { resweep_deg: 0.0, ..Settings::default().ndt });
    eprintln!("without the re-sweep: {without:?}");
    assert!(!without.is_empty(), "the re-sweep made no difference on these starts");
}
