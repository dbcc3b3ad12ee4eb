//! A scan made ready for registration: range-filtered, deskewed, voxelised (one cloud for
//! the map, one for odometry), or the typed reason it cannot be.

use super::*;

impl Localizer {
    /// The scan filtered and deskewed, as (odometry points, scan-to-map points), and
    /// whether it could be deskewed (`false`: the per-point times do not match).
    pub(super) fn preprocess(&self, scan: &ScanInput) -> std::result::Result<(Vec<Point>, Vec<Point>, bool), BadScan> {
        // Points beyond the window (less the rebuild distance) have no map to match.
        let reach = (self.o.max_range_m as f64).min(self.o.window_radius_m - self.o.window_rebuild_m).max(1.0) as f32;
        let (lo, hi) = (self.o.min_range_m * self.o.min_range_m, reach * reach);
        // Per-point times that do not match the points are not used (a deskew by made-up
        // times would bend the scan): the scan is registered as swept, and said so.
        let times = scan.t.filter(|t| t.len() == scan.points.len());
        let mut pts = Vec::with_capacity(scan.points.len());
        let mut ts = Vec::with_capacity(scan.points.len());
        for (i, p) in scan.points.iter().enumerate() {
            let d = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
            if p.iter().all(|c| c.is_finite()) && d >= lo && d <= hi {
                pts.push(*p);
                if let Some(t) = times {
                    ts.push(t[i]);
                }
            }
        }
        // Voxel grids grow with the scene (as KISS-ICP adapts its voxel to the range): a
        // big outdoor or atrium scan keeps ten times the voxels of a corridor at the same
        // leaf, so the leaf is enlarged (x1.5 steps) until the cloud fits the budget.
        let fit = |input: &[Point], leaf: f32, budget: usize| -> std::result::Result<Vec<Point>, BadScan> {
            let voxel = |p: &[Point], leaf| voxel_downsample(p, leaf).map_err(|e| BadScan::Voxel(e.to_string()));
            let mut leaf = leaf;
            let mut out = voxel(input, leaf)?;
            while out.len() > budget && leaf < 2.0 {
                leaf *= 1.5;
                out = voxel(&out, leaf)?;
            }
            Ok(out)
        };
        let deskewed = times.is_some() || scan.t.is_none();
        match times {
            Some(_) if !pts.is_empty() => {
                let mut twist = scan.twist.unwrap_or_else(|| {
                    let dt = scan.last_stamp_gap(self.last_stamp);
                    Twist::from_motion(&scan.odometry.unwrap_or(self.velocity), dt)
                });
                // The gyro measures the turn during the sweep directly.
                if let Some(w) = scan.gyro_z {
                    twist.w = Vector3::new(0.0, 0.0, w);
                }
                // Odometry registers the scans as swept, not deskewed: deskewed by the
                // motion odometry itself measured, a wrong step distorts both scans of the
                // next step, which then measures about minus the error (a robot that
                // stops sees its steps alternate +-0.1 m and grow until it is lost).
                // Swept at a steady motion, two scans are distorted alike and their step
                // is the motion.
                let (odo, loc) = rayon::join(
                    || fit(&pts, self.o.odometry_voxel_m, self.o.max_odometry_points),
                    || fit(&deskew(&pts, &ts, &twist, 0.0).0, self.o.scan_voxel_m, self.o.max_scan_points),
                );
                Ok((odo?, loc?, deskewed))
            }
            _ => {
                let loc = fit(&pts, self.o.scan_voxel_m, self.o.max_scan_points)?;
                // The coarser odometry grid from the finer one (a tenth of the points to sort).
                let odo = if self.o.odometry_voxel_m >= self.o.scan_voxel_m {
                    fit(&loc, self.o.odometry_voxel_m, self.o.max_odometry_points)?
                } else {
                    fit(&pts, self.o.odometry_voxel_m, self.o.max_odometry_points)?
                };
                Ok((odo, loc, deskewed))
            }
        }
    }
}
