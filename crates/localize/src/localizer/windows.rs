//! The sliding window of radius r on the current floor (Fig. 5): each floor's map prepared
//! once, the window cut around the robot, rebuilt in the background before it is needed.

use super::*;

impl Localizer {
    /// Prepares floor `k`'s map for registration (voxelised at `window_voxel_m` with
    /// per-point covariances), if not done yet: call it before the robot arrives on a
    /// floor (during the elevator ride, or for every floor at start-up) so the first scan
    /// there only selects its window. Done on demand otherwise.
    pub fn prepare_floor(&mut self, k: usize) -> Result<()> {
        if k >= self.floors.len() {
            return Err(Error::UnknownFloor(k.to_string()));
        }
        self.prepared_floor(k).map(|_| ())
    }

    /// The current floor's prepared map (see [`Localizer::prepare_floor`]): the window is
    /// then a selection, no covariances per rebuild.
    pub(super) fn prepared(&mut self) -> Result<std::sync::Arc<GaussianCloud>> {
        self.prepared_floor(self.floor)
    }

    pub(super) fn prepared_floor(&mut self, k: usize) -> Result<std::sync::Arc<GaussianCloud>> {
        if let Some(p) = &self.prepared[k] {
            return Ok(p.clone());
        }
        let f = &self.floors[k];
        let pts = voxel_downsample(&f.points, self.o.window_voxel_m).map_err(|e| Error::Map(e.to_string()))?;
        let cov = CovarianceOptions { k: 10, ..CovarianceOptions::default() };
        let cloud =
            GaussianCloud::new(pts, &cov, "floor map").map_err(|e| Error::Map(format!("floor {}: {e}", f.name)))?;
        let cloud = std::sync::Arc::new(cloud);
        self.prepared[k] = Some(cloud.clone());
        Ok(cloud)
    }

    /// Builds the window around `center` now.
    pub(super) fn build_window(&mut self, center: Vector3<f64>) -> Result<()> {
        let all = self.prepared()?;
        let name = self.floors[self.floor].name.clone();
        self.window = Some(make_window(&all, &name, center, &self.o)?);
        Ok(())
    }

    /// Starts building floor `k`'s window around `pose` on a thread of its own, to be
    /// taken by the first update that needs a window near there: before a floor change
    /// (the ride's carried pose) or as the robot nears the rebuild distance, so no update
    /// waits for a rebuild. The window is the same as one built on demand (only when it is
    /// ready differs), so results do not depend on the thread's timing.
    pub fn prefetch_window(&mut self, k: usize, pose: &Isometry3<f64>) -> Result<()> {
        if k >= self.floors.len() {
            return Err(Error::UnknownFloor(k.to_string()));
        }
        let all = self.prepared_floor(k)?;
        let (name, o, center) = (self.floors[k].name.clone(), self.o.clone(), pose.translation.vector);
        let handle = std::thread::spawn(move || make_window(&all, &name, center, &o));
        self.pending = Some(Pending { floor: k, center, handle });
        Ok(())
    }

    /// The prefetched window, if it is for the current floor within the rebuild distance
    /// of `c` (waiting for its thread if it is not done).
    pub(super) fn take_pending(&mut self, c: &Vector3<f64>) -> Option<Result<Window>> {
        let p = self.pending.take()?;
        let near = ((p.center.x - c.x).powi(2) + (p.center.y - c.y).powi(2)).sqrt() <= self.o.window_rebuild_m;
        if p.floor != self.floor || !near {
            return None;
        }
        Some(p.handle.join().unwrap_or_else(|_| Err(Error::Map("the window thread panicked".into()))))
    }

    pub(super) fn ensure_window(&mut self, at: &Isometry3<f64>) -> Result<f64> {
        let c = at.translation.vector;
        let d = self.window.as_ref().map(|w| ((w.center.x - c.x).powi(2) + (w.center.y - c.y).powi(2)).sqrt());
        if let Some(d) = d.filter(|&d| d <= self.o.window_rebuild_m) {
            // Halfway to the rebuild distance, the next window is started in the background,
            // centred as far ahead again (where the robot will be when it is needed), so
            // windows are still rebuilt every `window_rebuild_m`.
            if d > PREFETCH_SHARE * self.o.window_rebuild_m
                && self.pending.is_none()
                && let Some(w) = &self.window
            {
                let ahead = Vector3::new(2.0 * c.x - w.center.x, 2.0 * c.y - w.center.y, c.z);
                self.prefetch_window(self.floor, &Isometry3::from_parts(ahead.into(), at.rotation))?;
            }
            return Ok(0.0);
        }
        let t = Instant::now();
        match self.take_pending(&c) {
            Some(w) => self.window = Some(w?),
            None => self.build_window(c)?,
        }
        Ok(t.elapsed().as_secs_f64() * 1e3)
    }
}
