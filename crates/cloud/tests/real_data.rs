//! storey-cloud on the real files of `shared/data` (see their READMEs for the figures).

use nalgebra::{Matrix3, Vector3};
use std::collections::BTreeMap;
use storey_cloud::*;

fn lidar(name: &str) -> Option<PointCloud> {
    storey_testdata::file("lidar", name).map(|p| read(&p).unwrap())
}

#[test]
fn lidar_scans_read_with_the_readme_counts() {
    let Some(dir) = storey_testdata::dir("lidar") else { return };
    // (file, points, invalid at the origin, max intensity, intensity field name)
    for (file, points, zeros, max_i, field) in [
        ("fast_gicp_251370668.pcd", 69_088, 5_032, 215.0, "intensity"),
        ("fast_gicp_251371071.pcd", 69_792, 5_107, 187.0, "intensity"),
        ("small_gicp_target.ply", 69_088, 5_032, 215.0, "scalar_intensity"),
        ("small_gicp_source.ply", 69_792, 5_107, 187.0, "scalar_intensity"),
    ] {
        let c = read(&dir.join(file)).unwrap();
        assert_eq!(c.len(), points, "{file}");
        assert_eq!(c.shape(), None, "{file}");
        assert_eq!(c.count_invalid(), zeros, "{file}");
        assert_eq!(c.points().iter().filter(|p| **p == [0.0; 3]).count(), zeros, "{file}");
        let i = c.field_f32(field).unwrap_or_else(|| panic!("{file}: no {field}"));
        let (lo, hi) = i.iter().fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        assert_eq!((lo, hi), (0.0, max_i), "{file}");
        let cleaned = remove_invalid(&c, 0.0, f32::INFINITY);
        assert_eq!(cleaned.len(), points - zeros);
    }
    // The PLYs hold exactly the points of the PCDs.
    let a = read(&dir.join("fast_gicp_251370668.pcd")).unwrap();
    let b = read(&dir.join("small_gicp_target.ply")).unwrap();
    assert_eq!(a.points(), b.points());
    assert_eq!(a.field_f32("intensity"), b.field_f32("scalar_intensity"));
}

#[test]
fn pcd_fixtures_decode_to_the_same_values() {
    let Some(dir) = storey_testdata::dir("pcd_format") else { return };
    let ascii = read(&dir.join("pypcd4_ascii.pcd")).unwrap();
    let binary = read(&dir.join("pypcd4_binary.pcd")).unwrap();
    let compressed = read(&dir.join("pypcd4_binary_compressed.pcd")).unwrap();
    assert_eq!(ascii.len(), 213);
    assert_eq!(ascii, binary);
    assert_eq!(ascii, compressed);
    assert_eq!(ascii.points()[0], [0.93773, 0.33763, 0.0]);
    assert_eq!(ascii.field_f32("rgb").unwrap()[0], 4.2108e6);

    let cube: Vec<Point> = (0..8).map(|i| [(i >> 2 & 1) as f32, (i >> 1 & 1) as f32, (i & 1) as f32]).collect();
    let intensity: Vec<f32> = (1..=8).map(|i| i as f32 / 10.0).collect();
    for file in ["pypcd4_ascii_organized.pcd", "pypcd4_binary_compressed_organized.pcd"] {
        let c = read(&dir.join(file)).unwrap();
        assert_eq!(c.shape(), Some((4, 2)), "{file}");
        assert_eq!(c.points(), &cube[..], "{file}");
        assert_eq!(c.field_f32("intensity").unwrap(), &intensity[..], "{file}");
    }
    let multi = read(&dir.join("pypcd4_ascii_multi_count.pcd")).unwrap();
    assert_eq!(multi.points(), &cube[..]);
    let f = multi.field("intensity").unwrap();
    assert_eq!(f.count, 4);
    let expect: Vec<f32> = intensity.iter().flat_map(|&v| [v; 4]).collect();
    assert_eq!(f.data, FieldData::F32(expect));
}

#[test]
fn ouster_frames_read_with_time_and_ring() {
    let Some(dir) = storey_testdata::dir("lidar-ouster") else { return };
    for (file, points) in
        [("os1-128_001795.pcd", 107_647), ("os1-128_001796.pcd", 107_357), ("os1-128_001797.pcd", 107_532)]
    {
        let c = read(&dir.join(file)).unwrap();
        assert_eq!(c.len(), points);
        let names: Vec<&str> = c.fields().iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["intensity", "t", "ring"]);
        let t = c.field_f32("t").unwrap();
        assert!(t.iter().all(|&t| (0.0..0.1).contains(&t)));
        let FieldData::U16(ring) = &c.field("ring").unwrap().data else { panic!("ring is not u16") };
        assert_eq!(ring.iter().max(), Some(&127));
        assert_eq!(ring[0], 0);
    }
}

/// Every real file, written in every encoding, reads back identical.
#[test]
fn round_trips_in_every_encoding() {
    let (Some(lidar), Some(fmt), Some(ouster)) =
        (storey_testdata::dir("lidar"), storey_testdata::dir("pcd_format"), storey_testdata::dir("lidar-ouster"))
    else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let mut files: Vec<_> =
        [lidar, fmt].iter().flat_map(|d| std::fs::read_dir(d).unwrap()).map(|e| e.unwrap().path()).collect();
    files.push(ouster.join("os1-128_001795.pcd"));
    files.retain(|p| Format::from_extension(p).is_some());
    assert!(files.len() >= 10);
    for file in files {
        let c = read(&file).unwrap();
        for (ext, enc) in [
            ("pcd", Encoding::Ascii),
            ("pcd", Encoding::Binary),
            ("pcd", Encoding::Compressed),
            ("ply", Encoding::Ascii),
            ("ply", Encoding::Binary),
            ("ply", Encoding::BinaryBigEndian),
        ] {
            let out = tmp.path().join(format!("rt.{ext}"));
            write(&out, &c, enc).unwrap();
            let back = read(&out).unwrap();
            let what = format!("{} as {ext} {enc:?}", file.display());
            if ext == "pcd" {
                assert_eq!(back, c, "{what}");
                continue;
            }
            // PLY has no organized shape, viewpoint or COUNT: compare points and fields.
            assert_eq!(back.points(), c.points(), "{what}");
            if c.fields().iter().all(|f| f.count == 1) {
                assert_eq!(back.fields(), c.fields(), "{what}");
            }
        }
    }
}

/// The obvious voxel grid: a sorted map from voxel coordinates to sums.
fn brute_voxels(points: &[Point], leaf: f32) -> Vec<Point> {
    let mut m: BTreeMap<[i64; 3], ([f64; 3], usize)> = BTreeMap::new();
    for p in points {
        let e = m.entry(p.map(|c| (c as f64 / leaf as f64).floor() as i64)).or_insert(([0.0; 3], 0));
        (0..3).for_each(|a| e.0[a] += p[a] as f64);
        e.1 += 1;
    }
    let mut v: Vec<Point> = m.values().map(|(s, n)| s.map(|v| (v / *n as f64) as f32)).collect();
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v
}

#[test]
fn downsampling_real_scans_matches_brute_force() {
    let Some(c) = lidar("fast_gicp_251370668.pcd") else { return };
    let c = remove_invalid(&c, 0.0, f32::INFINITY);
    for leaf in [0.1, 0.25, 0.5] {
        let mut ours = voxel_downsample(c.points(), leaf).unwrap();
        ours.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_eq!(ours, brute_voxels(c.points(), leaf), "leaf {leaf}");
    }
}

#[test]
fn covariances_on_a_real_scan_match_brute_force() {
    let Some(c) = lidar("small_gicp_source.ply") else { return };
    let pts = voxel_downsample(remove_invalid(&c, 0.0, f32::INFINITY).points(), 0.25).unwrap();
    let tree = KdTree::build(&pts);
    let raw = CovarianceOptions { regularization: Regularization::None, ..Default::default() };
    let ours = estimate_covariances(&pts, &tree, &raw).unwrap();
    let plane = estimate_covariances(&pts, &tree, &CovarianceOptions::default()).unwrap();
    let brute = BruteForce(&pts);
    let mut nn = Vec::new();
    let mut worst_cov = 0f64;
    // Every 7th point: brute-force kNN and a textbook covariance and eigen-decomposition.
    for i in (0..pts.len()).step_by(7) {
        brute.knn(&pts[i], 20, &mut nn);
        let q: Vec<Vector3<f64>> = nn
            .iter()
            .map(|n| pts[n.index as usize])
            .map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .collect();
        let mean = q.iter().sum::<Vector3<f64>>() / q.len() as f64;
        let cov = q.iter().map(|v| (v - mean) * (v - mean).transpose()).sum::<Matrix3<f64>>() / q.len() as f64;
        let scale = cov.amax().max(1e-12);
        worst_cov = worst_cov.max((ours.covariances[i].cast::<f64>() - cov).amax() / scale);
        let eig = nalgebra::SymmetricEigen::new(cov);
        let (imin, lmin) =
            eig.eigenvalues.iter().enumerate().fold((0, f64::MAX), |b, (j, &l)| if l < b.1 { (j, l) } else { b });
        let mut sorted: Vec<f64> = eig.eigenvalues.iter().copied().collect();
        sorted.sort_by(f64::total_cmp);
        // The normal is only defined when the smallest eigenvalue is well separated.
        if sorted[1] > 4.0 * lmin {
            let n = eig.eigenvectors.column(imin);
            let ours_n = Vector3::new(ours.normals[i][0] as f64, ours.normals[i][1] as f64, ours.normals[i][2] as f64);
            assert!(ours_n.dot(&n).abs() > 0.999, "point {i}: normal {ours_n:?} vs {n:?}");
            let reg = Matrix3::identity() - n * n.transpose() * (1.0 - 1e-3);
            assert!((plane.covariances[i].cast::<f64>() - reg).amax() < 1e-3, "point {i}");
        }
    }
    assert!(worst_cov < 1e-4, "relative covariance error {worst_cov}");
    assert!(matches!(
        estimate_covariances(&pts[..5], &KdTree::build(&pts[..5]), &CovarianceOptions::default()),
        Err(Error::TooFewPoints { needed: 20, got: 5, .. })
    ));
}
