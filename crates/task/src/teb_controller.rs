//! The timed elastic band behind the [`Controller`] seam (seed paper IV.B.2): the two
//! lasers' returns go into the map frame, thinned to one per 5 cm cell, all of them static
//! obstacles; the people tracker adds the moving ones as discs with their velocities;
//! [`Teb::plan`] gives the command, ramped within the base's acceleration limits.

use storey_perceive::{Tracker, TrackerOptions};
use storey_plan::teb::{Band, DynamicObstacle, Footprint, Teb, TebOptions, TebProblem, TebStop};

use crate::config::{BaseConfig, config_error};
use crate::controller::{Controller, LocalContext, Stop};
use crate::error::Result;
use crate::output::Velocity;

/// Laser returns are thinned to one per cell of this size (m).
const THIN_CELL_M: f64 = 0.05;
/// Path points searched ahead of the last progress point for the nearest one.
const PROGRESS_WINDOW: usize = 60;

/// The timed-elastic-band controller.
#[derive(Clone, Debug)]
pub struct TebController {
    teb: Teb,
    tracker: Tracker,
    path: Vec<[f64; 2]>,
    progress: usize,
    reverse: bool,
    last: Velocity,
    time_s: f64,
    limits: [f64; 2],
}

impl TebController {
    /// A controller for this base (its footprint) with these band and tracker settings.
    pub fn new(teb: TebOptions, tracker: TrackerOptions, base: &BaseConfig) -> Result<TebController> {
        let footprint = Footprint::new(&base.footprint).map_err(config_error)?;
        let limits = [teb.a_max_mps2, teb.alpha_max_rps2];
        Ok(TebController {
            teb: Teb::new(teb, footprint).map_err(config_error)?,
            tracker: Tracker::new(tracker),
            path: Vec::new(),
            progress: 0,
            reverse: false,
            last: Velocity::default(),
            time_s: 0.0,
            limits,
        })
    }

    /// The band that drove in the last step.
    pub fn band(&self) -> &Band {
        self.teb.band()
    }

    /// Every candidate band of the last step, the driving one first.
    pub fn bands(&self) -> impl Iterator<Item = &Band> {
        self.teb.bands()
    }

    /// `target` reached from the last command within the acceleration limits over `dt`.
    fn ramp(&mut self, target: Velocity, dt: f64) -> Velocity {
        let (a, alpha) = (self.limits[0] * dt, self.limits[1] * dt);
        let v = self.last.v_mps + (target.v_mps - self.last.v_mps).clamp(-a, a);
        let w = self.last.w_rps + (target.w_rps - self.last.w_rps).clamp(-alpha, alpha);
        self.last = Velocity { v_mps: v, w_rps: w };
        self.last
    }
}

impl Controller for TebController {
    fn set_path(&mut self, path: &[[f64; 2]]) {
        self.path = path.to_vec();
        self.progress = 0;
        self.teb.reset();
    }

    /// Drives the path backwards (out of an elevator car, Fig. 15 f-h).
    fn set_reverse(&mut self, reverse: bool) -> bool {
        if reverse != self.reverse {
            self.reverse = reverse;
            self.teb.reset();
        }
        true
    }

    fn compute(&mut self, ctx: &LocalContext) -> std::result::Result<Velocity, Stop> {
        let Some(&goal) = self.path.last() else { return Err(Stop::NoPath) };
        let e = ctx.pose;
        let d = |p: &[f64; 2]| (p[0] - e[0]).hypot(p[1] - e[1]);
        if d(&goal) < ctx.goal_tolerance_m {
            self.last = Velocity::default();
            return Err(Stop::GoalReached);
        }
        let hi = (self.progress + PROGRESS_WINDOW).min(self.path.len());
        if let Some(j) = (self.progress..hi).min_by(|&a, &b| d(&self.path[a]).total_cmp(&d(&self.path[b]))) {
            self.progress = j;
        }
        // The returns in the map frame, one per cell (first seen wins: deterministic).
        let (s, c) = e[2].sin_cos();
        let mut cells = std::collections::HashSet::new();
        let points: Vec<[f64; 2]> = ctx
            .front
            .iter()
            .chain(ctx.rear)
            .map(|p| [e[0] + c * p[0] - s * p[1], e[1] + s * p[0] + c * p[1]])
            .filter(|p| cells.insert(((p[0] / THIN_CELL_M).floor() as i64, (p[1] / THIN_CELL_M).floor() as i64)))
            .collect();
        self.time_s += ctx.dt.max(0.0);
        // A moving track's returns stay static points too: a wall corner mistaken for a
        // walking person must still not be driven into (seen in building B's corridor).
        self.tracker.update(&points, self.time_s);
        let o = self.tracker.options();
        let people: Vec<DynamicObstacle> = (self.tracker.tracks().iter())
            .filter(|t| t.moving(o))
            .map(|t| DynamicObstacle { position: t.position, velocity: t.velocity, radius_m: t.radius_m })
            .collect();
        let problem = TebProblem {
            start: e,
            velocity: [self.last.v_mps, self.last.w_rps],
            path: &self.path[self.progress..],
            goal_heading: None,
            reverse: self.reverse,
            obstacles: &points,
            people: &people,
        };
        match self.teb.plan(&problem) {
            Ok(cmd) => Ok(self.ramp(Velocity { v_mps: cmd.v_mps, w_rps: cmd.w_rps }, ctx.dt)),
            Err(TebStop::NoPath) => Err(Stop::NoPath),
            Err(TebStop::Blocked | TebStop::Infeasible) => {
                // Brake within the limits; once standing, say why.
                if self.last.v_mps.abs() > 1e-6 || self.last.w_rps.abs() > 1e-6 {
                    Ok(self.ramp(Velocity::default(), ctx.dt))
                } else {
                    Err(Stop::Obstacle)
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::RobotConfig;

    fn controller() -> TebController {
        let c = RobotConfig::default();
        let mut t = TebController::new(c.teb, c.tracker, &c.base).unwrap();
        let path: Vec<[f64; 2]> = (0..=50).map(|i| [i as f64 * 0.1, 0.0]).collect();
        t.set_path(&path);
        t
    }

    fn ctx<'a>(pose: [f64; 3], front: &'a [[f64; 2]]) -> LocalContext<'a> {
        LocalContext { pose, front, rear: &[], dt: 0.1, goal_tolerance_m: 0.2 }
    }

    #[test]
    fn it_ramps_within_the_base_limits_stands_before_a_wall_and_stops_at_the_goal() {
        let base = RobotConfig::default().base;
        let mut t = controller();
        let mut last = Velocity::default();
        for _ in 0..20 {
            let v = t.compute(&ctx([0.0; 3], &[])).expect("drives");
            assert!((v.v_mps - last.v_mps).abs() <= base.a_max_mps2 * 0.1 + 1e-9, "{v:?} after {last:?}");
            assert!((v.w_rps - last.w_rps).abs() <= base.alpha_max_rps2 * 0.1 + 1e-9);
            last = v;
        }
        assert!(last.v_mps > 1.0, "reached cruise: {last:?}");
        assert_eq!(t.compute(&ctx([4.95, 0.0, 0.0], &[])), Err(Stop::GoalReached));
        // A wall 10 cm ahead of the footprint, 10 m wide (base frame): it never moves
        // towards it (it waits, or edges back).
        let wall: Vec<[f64; 2]> = (-100..=100).map(|i| [0.4, i as f64 * 0.05]).collect();
        let mut t = controller();
        for _ in 0..10 {
            match t.compute(&ctx([0.0; 3], &wall)) {
                Ok(v) => assert!(v.v_mps <= 0.0, "{v:?}"),
                Err(s) => assert_eq!(s, Stop::Obstacle),
            }
        }
        assert_eq!(controller_without_path().compute(&ctx([0.0; 3], &[])), Err(Stop::NoPath));
    }

    fn controller_without_path() -> TebController {
        let c = RobotConfig::default();
        TebController::new(c.teb, c.tracker, &c.base).unwrap()
    }

    #[test]
    fn a_bad_band_setting_names_its_field() {
        let e = RobotConfig::from_toml("controller = \"teb\"\n[teb]\ndt_ref_s = -1\n", "robot.toml").unwrap_err();
        assert!(e.to_string().contains("teb.dt_ref_s"), "{e}");
        let c = RobotConfig::from_toml("controller = \"teb\"\n[base]\nv_max_mps = 0.7\n", "robot.toml").unwrap();
        assert_eq!(
            (c.controller, c.teb.v_max_mps),
            (crate::config::ControllerKind::Teb, 0.7),
            "the band takes the base's limit"
        );
    }

    /// A person standing still on the path, `at` metres along it, with the goal `beyond`
    /// metres past their centre: the base drives at cruise from 0 and must stop clear of
    /// them (their laser returns are what it sees: the near half of a 0.25 m circle).
    /// Returns the closest approach between the base's centre and the person's.
    fn standing_person(at: f64, beyond: f64, lateral: f64) -> f64 {
        let c = RobotConfig::default();
        let mut t = TebController::new(c.teb, c.tracker, &c.base).unwrap();
        let end = at + beyond;
        let path: Vec<[f64; 2]> = (0..=(end / 0.1).round() as usize).map(|i| [i as f64 * 0.1, 0.0]).collect();
        t.set_path(&path);
        let person = [at, lateral];
        let mut pose = [0.0f64, 0.0, 0.0];
        let mut closest = f64::INFINITY;
        for _ in 0..200 {
            let (s, co) = pose[2].sin_cos();
            let pts: Vec<[f64; 2]> = (0..180)
                .map(|k| {
                    let a = k as f64 * 2f64.to_radians();
                    let w = [person[0] + 0.25 * a.cos(), person[1] + 0.25 * a.sin()];
                    let (dx, dy) = (w[0] - pose[0], w[1] - pose[1]);
                    [co * dx + s * dy, -s * dx + co * dy]
                })
                .filter(|b| b[0] > 0.0)
                .collect();
            let ctx = LocalContext { pose, front: &pts, rear: &[], dt: 0.1, goal_tolerance_m: 0.2 };
            let v = t.compute(&ctx).unwrap_or_default();
            let yaw = pose[2] + v.w_rps * 0.05;
            pose = [pose[0] + v.v_mps * 0.1 * yaw.cos(), pose[1] + v.v_mps * 0.1 * yaw.sin(), pose[2] + v.w_rps * 0.1];
            closest = closest.min((pose[0] - person[0]).hypot(pose[1] - person[1]));
        }
        closest
    }

    #[test]
    fn a_person_standing_at_the_goal_is_not_driven_into() {
        let c = RobotConfig::default();
        let fp = storey_plan::teb::Footprint::new(&c.base.footprint).unwrap();
        let touch = fp.radius_m().min(c.base.front_m()) + 0.25;
        for (at, beyond, lateral) in
            [(3.0, 0.3, 0.0), (3.0, 0.0, 0.0), (3.0, -0.3, 0.0), (2.0, 0.2, 0.1), (4.0, 0.5, -0.1)]
        {
            let closest = standing_person(at, beyond, lateral);
            eprintln!(
                "person at {at} m (goal {beyond:+} m past, {lateral:+} m aside): closest {closest:.3} m, touching below {touch:.3}"
            );
            assert!(closest > touch, "drove into a standing person: {closest:.3} m");
        }
    }
}
