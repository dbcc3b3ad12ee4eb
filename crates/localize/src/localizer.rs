//! The localizer (see the crate docs).

use crate::deskew::{Twist, deskew};
use crate::error::{Error, Result};
use crate::event::{BadScan, Confidence, Estimate, Event, Rejection, StageTimes};
use crate::odometry::{NdtOdometry, odometry_map_options, odometry_options};
use crate::options::LocalizerOptions;
use crate::window::{PREFETCH_SHARE, Pending, Window, cell, make_window, planar, to_v};
use nalgebra::{Isometry3, Point3, Vector3};
use std::time::Instant;
use storey_cloud::{CovarianceOptions, Point, voxel_downsample};
use storey_register::{
    GaussianCloud, GicpOptions, OptimizerOptions, Registration, VgicpOptions, align_gicp, align_vgicp,
};

/// One floor of the map.
#[derive(Clone, Debug)]
pub struct FloorMap {
    /// Floor name.
    pub name: String,
    /// The floor's cloud in its own frame `M_k`.
    pub points: Vec<Point>,
    /// `T_B←M_k` from stacking.
    pub t_b_m: Isometry3<f64>,
}

/// One scan to localize.
#[derive(Clone, Copy, Debug)]
pub struct ScanInput<'a> {
    /// Time of the sweep's start (s).
    pub stamp: f64,
    /// Points in the sensor frame.
    pub points: &'a [Point],
    /// Per-point time from the sweep's start (s), for deskewing.
    pub t: Option<&'a [f32]>,
    /// Wheel-odometry motion since the previous scan, `T_prev←cur` of the sensor (between
    /// the two sweeps' start times): the prediction's seed.
    pub odometry: Option<Isometry3<f64>>,
    /// The sensor's twist **during** this sweep (wheel odometry measured over it), for the
    /// deskew. Kept apart from `odometry`, the motion between sweeps: a robot braking at
    /// the end of a gap moved less during the sweep than the gap's mean says. `None`: the
    /// mean twist of `odometry` (or of the motion model) over the gap.
    pub twist: Option<Twist>,
    /// Mean yaw rate from the IMU's gyro over the sweep (rad/s, sensor z up): used for
    /// the rotation of the deskew.
    pub gyro_z: Option<f64>,
}

/// The localizer.
pub struct Localizer {
    o: LocalizerOptions,
    floors: Vec<FloorMap>,
    floor: usize,
    pose: Isometry3<f64>,
    last_good: Isometry3<f64>,
    velocity: Isometry3<f64>,
    last_stamp: Option<f64>,
    odometry: NdtOdometry,
    window: Option<Window>,
    pending: Option<Pending>,
    failures: usize,
    lost: bool,
    odometry_step: Option<Isometry3<f64>>,
    prepared: Vec<Option<std::sync::Arc<GaussianCloud>>>,
    /// Overlap of the last accepted registration since the last floor change or
    /// initialisation (see `max_overlap_drop`).
    last_overlap: Option<f64>,
}

impl Localizer {
    /// A localizer over `floors`, not yet placed (call [`Localizer::set_floor`] or
    /// [`Localizer::initialize`]).
    pub fn new(floors: Vec<FloorMap>, o: LocalizerOptions) -> Result<Localizer> {
        if floors.is_empty() {
            return Err(Error::Map("no floor has a point cloud".into()));
        }
        for f in &floors {
            if f.points.len() < 100 {
                return Err(Error::Map(format!("floor {} has {} points (need 100 or more)", f.name, f.points.len())));
            }
        }
        let positive = [
            ("scan_voxel_m", o.scan_voxel_m as f64),
            ("odometry_voxel_m", o.odometry_voxel_m as f64),
            ("window_radius_m", o.window_radius_m),
            ("window_voxel_m", o.window_voxel_m as f64),
            ("resolution_m", o.resolution_m),
            ("odometry_resolution_m", o.odometry_resolution_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Setting { name, value: v.to_string(), expected: "a positive length in metres" });
            }
        }
        let n_floors = floors.len();
        if o.lost_after == 0 {
            return Err(Error::Setting { name: "lost_after", value: "0".into(), expected: "at least 1" });
        }
        let odometry = NdtOdometry::new(odometry_map_options(o.odometry_resolution_m), odometry_options());
        Ok(Localizer {
            odometry,
            o,
            floors,
            floor: 0,
            pose: Isometry3::identity(),
            last_good: Isometry3::identity(),
            velocity: Isometry3::identity(),
            last_stamp: None,
            window: None,
            pending: None,
            failures: 0,
            lost: false,
            odometry_step: None,
            prepared: vec![None; n_floors],
            last_overlap: None,
        })
    }

    /// The floors of a map bundle that have clouds, with their stacked transforms.
    pub fn from_bundle(bundle: &storey_map::Bundle, o: LocalizerOptions) -> Result<Localizer> {
        let mut floors = Vec::new();
        for f in &bundle.manifest.floors {
            let Some(points) = bundle.floor_cloud(&f.name).map_err(|e| Error::Map(e.to_string()))? else {
                continue;
            };
            let t_b_m = storey_cloud::pose::from_rows(&f.t_b_m);
            floors.push(FloorMap { name: f.name.clone(), points, t_b_m });
        }
        Localizer::new(floors, o)
    }

    /// The floors.
    pub fn floors(&self) -> &[FloorMap] {
        &self.floors
    }

    /// Index of the floor named `name`.
    pub fn floor_index(&self, name: &str) -> Option<usize> {
        self.floors.iter().position(|f| f.name == name)
    }

    /// The current floor.
    pub fn floor(&self) -> usize {
        self.floor
    }

    /// The current estimate `T_M_k←S`.
    pub fn pose(&self) -> Isometry3<f64> {
        self.pose
    }

    /// Lost (until re-initialisation succeeds).
    pub fn is_lost(&self) -> bool {
        self.lost
    }

    /// Puts the localizer on floor `k` at `pose` (`T_M_k←S`), as after an elevator ride:
    /// the window is rebuilt there and the next scans converge from it.
    pub fn set_floor(&mut self, k: usize, pose: Isometry3<f64>) -> Result<()> {
        if k >= self.floors.len() {
            return Err(Error::UnknownFloor(k.to_string()));
        }
        self.floor = k;
        self.pose = pose;
        self.last_good = pose;
        self.window = None;
        self.odometry.reset();
        self.velocity = Isometry3::identity();
        self.failures = 0;
        self.lost = false;
        self.last_overlap = None;
        Ok(())
    }

    /// `pose` on floor `from` carried into floor `to`'s frame through the building frame
    /// (an elevator does not turn the robot): `T_M_to←B · T_B←M_from · pose`.
    pub fn carry(&self, from: usize, to: usize, pose: &Isometry3<f64>) -> Result<Isometry3<f64>> {
        let (Some(a), Some(b)) = (self.floors.get(from), self.floors.get(to)) else {
            return Err(Error::UnknownFloor(format!("{from} or {to}")));
        };
        let mut p = b.t_b_m.inverse() * a.t_b_m * pose;
        // Same height above the floor as before.
        p.translation.vector.z = pose.translation.vector.z;
        Ok(p)
    }

    /// The scan filtered and deskewed, as (odometry points, scan-to-map points), and
    /// whether it could be deskewed (`false`: the per-point times do not match).
    fn preprocess(&self, scan: &ScanInput) -> std::result::Result<(Vec<Point>, Vec<Point>, bool), BadScan> {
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
    fn prepared(&mut self) -> Result<std::sync::Arc<GaussianCloud>> {
        self.prepared_floor(self.floor)
    }

    fn prepared_floor(&mut self, k: usize) -> Result<std::sync::Arc<GaussianCloud>> {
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
    fn build_window(&mut self, center: Vector3<f64>) -> Result<()> {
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
    fn take_pending(&mut self, c: &Vector3<f64>) -> Option<Result<Window>> {
        let p = self.pending.take()?;
        let near = ((p.center.x - c.x).powi(2) + (p.center.y - c.y).powi(2)).sqrt() <= self.o.window_rebuild_m;
        if p.floor != self.floor || !near {
            return None;
        }
        Some(p.handle.join().unwrap_or_else(|_| Err(Error::Map("the window thread panicked".into()))))
    }

    fn ensure_window(&mut self, at: &Isometry3<f64>) -> Result<f64> {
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

    fn align(&self, source: &GaussianCloud, guess: &Isometry3<f64>, iterations: usize) -> Option<Registration> {
        let w = self.window.as_ref()?;
        let optimizer = OptimizerOptions { max_iterations: iterations, ..OptimizerOptions::default() };
        match (&w.vgicp, &w.gicp) {
            (Some(map), _) => {
                align_vgicp(map, source, guess, &VgicpOptions { optimizer, ..VgicpOptions::default() }).ok()
            }
            (_, Some(cloud)) => align_gicp(
                cloud,
                source,
                guess,
                &GicpOptions { max_correspondence_m: self.o.resolution_m * 2.0, optimizer, ..GicpOptions::default() },
            )
            .ok(),
            _ => None,
        }
    }

    fn acceptable(&self, r: &Registration, prediction: &Isometry3<f64>) -> std::result::Result<(), Rejection> {
        let jump = prediction.inverse() * r.transform;
        let (dt, dr) = (jump.translation.vector.norm(), jump.rotation.angle());
        if !r.converged {
            return Err(Rejection::NotConverged { iterations: r.iterations });
        }
        if r.overlap < self.o.min_weak_overlap {
            return Err(Rejection::LowOverlap { overlap: r.overlap, min: self.o.min_weak_overlap });
        }
        // A partial match (a crowd, doors changed) is believed only where it confirms the
        // prediction; a jump on weak evidence is how a kidnapping or aliasing looks.
        if let Some(last) = self.last_overlap
            && r.overlap < self.o.min_overlap
            && r.overlap < last - self.o.max_overlap_drop
        {
            return Err(Rejection::OverlapFell { from: last, to: r.overlap });
        }
        if r.overlap < self.o.min_overlap && (dt > self.o.weak_jump_m || dr > self.o.weak_jump_rad) {
            return Err(Rejection::WeakCorrection {
                overlap: r.overlap,
                min: self.o.min_overlap,
                jump_m: dt,
                jump_rad: dr,
            });
        }
        if r.inlier_rmse_m > self.o.max_rmse_m {
            return Err(Rejection::Rmse { rmse_m: r.inlier_rmse_m, max_m: self.o.max_rmse_m });
        }
        if dt > self.o.max_jump_m || dr > self.o.max_jump_rad {
            return Err(Rejection::Jump { jump_m: dt, jump_rad: dr });
        }
        Ok(())
    }

    /// Searches position (a grid of `resolution_m` steps within `radius` of `xy`) and yaw
    /// (every 22.5°, or only `yaw` when given) for the pose whose scan best covers the
    /// floor's occupied voxels, then refines the best candidates by registration. Returns
    /// the accepted pose, if any.
    fn search(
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
                self.last_overlap = Some(r.overlap);
                self.pose = r.transform;
                self.last_good = r.transform;
                self.failures = 0;
                self.lost = false;
                self.velocity = Isometry3::identity();
                self.last_stamp = Some(scan.stamp);
                self.odometry.restart(&odo);
                Ok(true)
            }
            None => Ok(false),
        }
    }

    /// Localizes one scan.
    pub fn update(&mut self, scan: &ScanInput) -> Estimate {
        let mut times = StageTimes::default();
        let mut events = Vec::new();
        let before = self.pose;
        let t0 = Instant::now();
        let pre = self.preprocess(scan);
        times.preprocess = t0.elapsed().as_secs_f64() * 1e3;
        let guess = scan.odometry.unwrap_or(self.velocity);
        let usable = match pre {
            Ok((odo, loc, deskewed)) if loc.len() >= 20 && !odo.is_empty() => {
                if !deskewed {
                    let times = scan.t.map_or(0, <[f32]>::len);
                    events.push(Event::NotDeskewed { times, points: scan.points.len() });
                }
                Ok((odo, loc))
            }
            Ok((_, loc, _)) => Err(BadScan::TooFewPoints { in_range: loc.len(), total: scan.points.len() }),
            Err(e) => Err(e),
        };
        let (odo, loc) = match usable {
            Ok(clouds) => clouds,
            Err(bad) => {
                // Nothing usable: dead-reckon and say so.
                self.pose *= guess;
                self.failures += 1;
                events.push(Event::BadScan(bad));
                return self.finish(scan, None, false, events, times, Some(before));
            }
        };
        // 1. NDT odometry against the previous scan: the prediction (this scan's grid, the
        // next one's target, is built meanwhile). A failed step falls back to the guess.
        let t = Instant::now();
        let measured = match self.odometry.push(&odo, None, Some(&guess)) {
            Ok(Some(r)) if r.converged => Some(r.transform),
            _ => None,
        };
        // Gate the LiDAR step: no faster than the base moves, and near the wheels' own
        // motion when they report it (a jump neither allows is a kidnapping, not motion).
        let dt = scan.last_stamp_gap(self.last_stamp).max(1e-3);
        let measured = measured.filter(|m| {
            let fast = m.translation.vector.norm() > self.o.max_speed_mps * dt
                || m.rotation.angle() > self.o.max_turn_rps * dt;
            let off_wheels = scan.odometry.is_some_and(|w| {
                let d = w.inverse() * m;
                d.translation.vector.norm() > 0.3 || d.rotation.angle() > 10f64.to_radians()
            });
            !fast && !off_wheels
        });
        let step = measured.unwrap_or(guess);
        // The motion model (next guess, deskew) follows scan-to-scan odometry, not the
        // difference of map poses: map-registration noise fed back through the deskew
        // would otherwise grow into an oscillation.
        self.odometry_step = measured;
        let prediction = self.pose * step;
        times.odometry = t.elapsed().as_secs_f64() * 1e3;
        // 2. Scan to the current floor's window.
        match self.ensure_window(&prediction) {
            Ok(ms) => times.window = ms,
            Err(e) => {
                self.pose = prediction;
                self.failures += 1;
                events.push(Event::Rejected(Rejection::NoWindow(e)));
                return self.finish(scan, None, false, events, times, Some(before));
            }
        }
        let t = Instant::now();
        let cov = CovarianceOptions { k: 10, ..CovarianceOptions::default() };
        let source = GaussianCloud::new(loc, &cov, "scan").ok();
        let reg = source.as_ref().and_then(|s| self.align(s, &prediction, 20));
        times.registration = t.elapsed().as_secs_f64() * 1e3;
        let verdict = match &reg {
            Some(r) => self.acceptable(r, &prediction),
            None => Err(Rejection::Failed),
        };
        let accepted = verdict.is_ok();
        match (&verdict, &reg) {
            (Ok(()), Some(r)) => {
                self.pose = r.transform;
                self.last_good = r.transform;
                self.failures = 0;
                self.last_overlap = Some(r.overlap);
            }
            (Err(why), _) => {
                self.pose = prediction;
                self.failures += 1;
                events.push(Event::Rejected(why.clone()));
            }
            (Ok(()), None) => {}
        }
        if self.failures >= self.o.lost_after && !self.lost {
            self.lost = true;
            events.push(Event::Lost);
        }
        // 3. Lost: search around the last good pose.
        if self.lost
            && let Some(src) = &source
        {
            let t = Instant::now();
            let lg = self.last_good.translation.vector;
            if let Some(r) = self.search(src, [lg.x, lg.y], lg.z, None, self.o.recover_radius_m) {
                self.last_overlap = Some(r.overlap);
                self.pose = r.transform;
                self.last_good = r.transform;
                self.failures = 0;
                self.lost = false;
                self.velocity = Isometry3::identity();
                events.push(Event::Recovered);
            }
            times.recovery = t.elapsed().as_secs_f64() * 1e3;
        }
        let recovered = events.contains(&Event::Recovered);
        self.finish(scan, reg, accepted, events, times, (!recovered).then_some(before))
    }

    fn finish(
        &mut self,
        scan: &ScanInput,
        reg: Option<Registration>,
        accepted: bool,
        events: Vec<Event>,
        times: StageTimes,
        before: Option<Isometry3<f64>>,
    ) -> Estimate {
        if let Some(p) = before {
            let step = self.odometry_step.take();
            self.velocity = self.motion_model(step, p.inverse() * self.pose, accepted, scan);
        }
        self.last_stamp = Some(scan.stamp);
        let (fitness, overlap, rmse_m) =
            reg.as_ref().map_or((f64::INFINITY, 0.0, f64::INFINITY), |r| (r.fitness, r.overlap, r.inlier_rmse_m));
        // A degenerate fit (a featureless corridor) keeps the prediction along the weak
        // direction: accepted, but not with high confidence.
        let degenerate = reg.as_ref().is_some_and(|r| r.degenerate);
        let confidence =
            if accepted && overlap >= self.o.high_overlap && !degenerate { Confidence::High } else { Confidence::Low };
        Estimate {
            stamp: scan.stamp,
            floor: self.floor,
            pose: self.pose,
            accepted,
            confidence,
            fitness,
            overlap,
            rmse_m,
            lost: self.lost,
            events,
            times,
        }
    }
}

impl Localizer {
    /// The motion to assume for the next scan (its odometry guess and deskew): the NDT
    /// step where the accepted map pose confirms it (smooth, and free of map-registration
    /// noise), the map pose difference where they disagree, and never faster than the
    /// base can move (a bad step fed back through the deskew would feed on itself).
    fn motion_model(
        &self,
        step: Option<Isometry3<f64>>,
        diff: Isometry3<f64>,
        accepted: bool,
        scan: &ScanInput,
    ) -> Isometry3<f64> {
        let dt = scan.last_stamp_gap(self.last_stamp).max(1e-3);
        let plausible = |m: &Isometry3<f64>| {
            m.translation.vector.norm() <= self.o.max_speed_mps * dt && m.rotation.angle() <= self.o.max_turn_rps * dt
        };
        let close = |a: &Isometry3<f64>, b: &Isometry3<f64>| {
            let d = a.inverse() * b;
            d.translation.vector.norm() < 0.1 && d.rotation.angle() < 3f64.to_radians()
        };
        let m = match step {
            Some(s) if accepted => {
                if close(&s, &diff) {
                    s
                } else {
                    diff
                }
            }
            Some(s) => s,
            None if accepted => diff,
            None => Isometry3::identity(),
        };
        if plausible(&m) { m } else { Isometry3::identity() }
    }
}

impl ScanInput<'_> {
    fn last_stamp_gap(&self, last: Option<f64>) -> f64 {
        match last {
            Some(l) if self.stamp > l => self.stamp - l,
            _ => 0.1,
        }
    }
}
