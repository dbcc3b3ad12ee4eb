//! The localizer (see the crate docs). This file holds its state, the floor changes and
//! the per-scan update; `preprocess`, `windows` (the sliding window), `accept`
//! (registration and its acceptance), `init` (re-initialisation) and `motion` (the
//! motion model) hold the stages.

mod accept;
mod init;
mod motion;
mod preprocess;
mod windows;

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
                self.adopt(&r);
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
