//! (Re-)initialisation: a search around a guess (a grid of positions and headings) when
//! the robot starts, is lost, or leaves an elevator.

use super::*;

impl Localizer {
    /// Searches position (a grid of `resolution_m` steps within `radius` of `xy`) and yaw
    /// (every 22.5°, or only `yaw` when given) for the pose whose scan best covers the
    /// floor's occupied voxels, then refines the best candidates by registration. Returns
    /// the accepted pose, if any.
    pub(super) fn search(
        &mut self,
        source: &GaussianCloud,
        xy: [f64; 2],
        z: f64,
        yaw: Option<f64>,
        radius: f64,
    ) -> Option<Registration> {
        self.ensure_window(&planar(xy[0], xy[1], z, 0.0)).ok()?;
        let w = self.window.as_ref()?;
        let step = 2.0 * self.o.resolution_m;
        let sample: Vec<Vector3<f64>> =
            source.points.iter().step_by((source.points.len() / 300).max(1)).map(to_v).collect();
        let yaws: Vec<f64> = match yaw {
            Some(y) => vec![y],
            None => (0..16).map(|i| i as f64 * std::f64::consts::TAU / 16.0).collect(),
        };
        let n = (radius / step).ceil() as i32;
        let mut cands: Vec<(f64, Isometry3<f64>)> = Vec::new();
        for i in -n..=n {
            for j in -n..=n {
                let (dx, dy) = (i as f64 * step, j as f64 * step);
                if dx * dx + dy * dy > radius * radius {
                    continue;
                }
                for &yw in &yaws {
                    let t = planar(xy[0] + dx, xy[1] + dy, z, yw);
                    let hits = sample
                        .iter()
                        .filter(|p| w.occupied.contains(&cell(&(t * Point3::from(**p)).coords, self.o.resolution_m)))
                        .count();
                    cands.push((hits as f64 / sample.len().max(1) as f64, t));
                }
            }
        }
        cands.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut found: Vec<Registration> = Vec::new();
        for (_, guess) in cands.iter().take(8) {
            let Some(r) = self.align(source, guess, 30) else { continue };
            if r.converged
                && r.overlap >= self.o.high_overlap.max(self.o.min_overlap)
                && r.inlier_rmse_m <= self.o.max_rmse_m
            {
                found.push(r);
            }
        }
        found.sort_by(|a, b| b.overlap.total_cmp(&a.overlap));
        let best = found.first().copied();
        // Ambiguous (a corridor repeats itself): a different pose fits as well.
        if let Some(b) = &best {
            let rival = found.iter().skip(1).find(|r| {
                let d = b.transform.inverse() * r.transform;
                d.translation.vector.norm() > 1.0 || d.rotation.angle() > 20f64.to_radians()
            });
            if rival.is_some_and(|r| r.overlap > b.overlap - 0.02) {
                return None;
            }
        }
        best
    }

    /// Global (re-)initialisation on floor `k` from a coarse prior: a position and,
    /// optionally, a yaw; searches within `radius` m. `Ok(true)` when found.
    pub fn initialize(
        &mut self,
        k: usize,
        scan: &ScanInput,
        xy: [f64; 2],
        z: f64,
        yaw: Option<f64>,
        radius: f64,
    ) -> Result<bool> {
        if k >= self.floors.len() {
            return Err(Error::UnknownFloor(k.to_string()));
        }
        if self.floor != k {
            self.window = None;
        }
        self.floor = k;
        let Ok((odo, loc, _)) = self.preprocess(scan) else { return Ok(false) };
        let cov = CovarianceOptions { k: 10, ..CovarianceOptions::default() };
        let Ok(source) = GaussianCloud::new(loc, &cov, "scan") else { return Ok(false) };
        match self.search(&source, xy, z, yaw, radius) {
            Some(r) => {
                self.adopt(&r);
                self.last_stamp = Some(scan.stamp);
                self.odometry.restart(&odo);
                Ok(true)
            }
            None => Ok(false),
        }
    }

    /// Takes a search's registration as the pose: found, not lost, standing still.
    pub(super) fn adopt(&mut self, r: &Registration) {
        self.last_overlap = Some(r.overlap);
        self.pose = r.transform;
        self.last_good = r.transform;
        self.failures = 0;
        self.lost = false;
        self.velocity = Isometry3::identity();
    }
}
