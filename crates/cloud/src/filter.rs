//! Point filters: invalid returns and range, crop box, crop radius.
//!
//! Each filter returns a new unorganized cloud with every field of the kept points.

use crate::cloud::{Point, PointCloud};

/// Keeps the points that are finite, not exactly `(0, 0, 0)` and whose distance from
/// the origin lies in `[min_range, max_range]` (metres).
///
/// The real scans in `shared/data/lidar` store ~5k missed returns at exactly the origin;
/// `remove_invalid(&cloud, 0.0, f32::INFINITY)` drops just those and the non-finite ones.
pub fn remove_invalid(cloud: &PointCloud, min_range: f32, max_range: f32) -> PointCloud {
    let (lo, hi) = (min_range * min_range, max_range * max_range);
    keep(cloud, |p| {
        let r2 = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
        crate::cloud::is_valid(p) && r2 >= lo && r2 <= hi
    })
}

/// Keeps the points inside the axis-aligned box `[min, max]` (inclusive).
pub fn crop_box(cloud: &PointCloud, min: Point, max: Point) -> PointCloud {
    keep(cloud, |p| (0..3).all(|a| p[a] >= min[a] && p[a] <= max[a]))
}

/// Keeps the points within `radius` metres of `center` (the sliding window of the
/// localization, paper section IV.A.3).
pub fn crop_radius(cloud: &PointCloud, center: Point, radius: f32) -> PointCloud {
    let r2 = radius * radius;
    keep(cloud, |p| {
        let d = [p[0] - center[0], p[1] - center[1], p[2] - center[2]];
        d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r2
    })
}

/// Keeps the points for which `pred` holds (non-finite points fail every comparison).
pub fn keep(cloud: &PointCloud, pred: impl Fn(&Point) -> bool) -> PointCloud {
    let idx: Vec<usize> = cloud.points().iter().enumerate().filter(|(_, p)| pred(p)).map(|(i, _)| i).collect();
    cloud.select(&idx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::FieldData;

    fn cloud() -> PointCloud {
        PointCloud::from_points(vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [f32::NAN, 1.0, 1.0],
            [3.0, 4.0, 0.0],
            [0.1, 0.0, 0.0],
            [f32::INFINITY, 0.0, 0.0],
        ])
        .with_field("intensity", FieldData::F32(vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]))
        .unwrap()
    }

    #[test]
    fn invalid_and_range() {
        let c = cloud();
        let all = remove_invalid(&c, 0.0, f32::INFINITY);
        assert_eq!(all.points(), &[[1.0, 0.0, 0.0], [3.0, 4.0, 0.0], [0.1, 0.0, 0.0]]);
        assert_eq!(all.field_f32("intensity").unwrap(), &[1.0, 3.0, 4.0]);
        let ranged = remove_invalid(&c, 0.5, 5.0);
        assert_eq!(ranged.field_f32("intensity").unwrap(), &[1.0, 3.0]);
        let near = remove_invalid(&c, 0.5, 4.99);
        assert_eq!(near.field_f32("intensity").unwrap(), &[1.0]);
    }

    #[test]
    fn boxes_and_radii() {
        let c = cloud();
        let b = crop_box(&c, [0.5, -1.0, -1.0], [3.0, 4.0, 1.0]);
        assert_eq!(b.field_f32("intensity").unwrap(), &[1.0, 3.0]);
        let r = crop_radius(&c, [3.0, 4.0, 0.0], 4.5);
        assert_eq!(r.field_f32("intensity").unwrap(), &[1.0, 3.0]);
        assert!(crop_radius(&c, [100.0, 0.0, 0.0], 1.0).is_empty());
    }
}
