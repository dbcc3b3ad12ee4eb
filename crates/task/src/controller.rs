//! The local controller seam (Nav2's `Controller`): the robot hands it the current floor
//! leg once and its local context every step, and gets a velocity or a typed reason to
//! stop. [`PurePursuit`] is the first implementation; the timed elastic band of the
//! local-planner issue is the next behind the same trait.

use crate::config::{BaseConfig, PursuitOptions};
use crate::output::Velocity;
use crate::pose::Pose2;
use storey_plan::teb::Footprint;

/// What a controller sees in one step.
#[derive(Clone, Copy, Debug)]
pub struct LocalContext<'a> {
    /// The base's pose now on the current floor (m, rad; map frame `M_k`).
    pub pose: Pose2,
    /// Front laser returns in the base frame (m), empty when no scan came.
    pub front: &'a [[f64; 2]],
    /// Rear laser returns in the base frame (m).
    pub rear: &'a [[f64; 2]],
    /// Time since the previous step (s).
    pub dt: f64,
    /// The leg ends when the base is this close to its last point (m).
    pub goal_tolerance_m: f64,
}

/// Why a controller gives no velocity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Stop {
    /// The end of the path is within tolerance.
    GoalReached,
    /// Something is in the stopping box: the base waits.
    Obstacle,
    /// No path was set.
    NoPath,
}

/// A local controller.
pub trait Controller {
    /// Starts following `path` (points on the current floor, map frame, m).
    fn set_path(&mut self, path: &[[f64; 2]]);
    /// The command for this step.
    fn compute(&mut self, ctx: &LocalContext) -> Result<Velocity, Stop>;
    /// Drives the paths set from now on backwards (`true`) or forwards; returns whether
    /// this controller can. One that can also drives the robot into and out of elevator
    /// cars (out in reverse, seed paper Fig. 15 f-h); for one that cannot, the robot makes
    /// those moves straight itself.
    fn set_reverse(&mut self, reverse: bool) -> bool {
        let _ = reverse;
        false
    }
}

/// Gain of the turn on the spot (rad/s per rad of heading error) ...
const TURN_GAIN: f64 = 1.5;
/// ... and its top rate (rad/s).
const TURN_MAX_RPS: f64 = 1.0;
/// Speed lost per radian of heading error (share of cruise), down to ...
const HEADING_SLOWDOWN: f64 = 0.6;
/// ... this share of cruise.
const MIN_SPEED_SHARE: f64 = 0.3;
/// Near the goal the speed is at most `GOAL_APPROACH[0] + GOAL_APPROACH[1] · distance`
/// (m/s): the base brakes at 0.8 m/s² and stops within centimetres of the end.
const GOAL_APPROACH: [f64; 2] = [0.25, 0.8];
/// Path points searched ahead of the last progress point.
const PROGRESS_WINDOW: usize = 30;
/// Beyond the goal, the stopping box reaches this past the footprint's front (m): a goal
/// just before a closed door or a wall is reached, not waited at.
const GOAL_BOX_MARGIN_M: f64 = 0.05;

/// The command's arc is swept this far ahead in time (s) ...
const SWEEP_S: f64 = 1.0;
/// ... at this step (s).
const SWEEP_STEP_S: f64 = 0.1;

/// Pure pursuit on the estimate, with Nav2's collision-monitor zones on the front laser:
/// slower where something is near the way ahead, stopped while something is in the
/// box in front of the base or in the way of the footprint swept along the command's
/// arc (Nav2's "approach" model: the box alone misses a person beside the front corner
/// that a turn swings into), and a short back-up (Nav2's recovery) after waiting.
#[derive(Clone, Debug)]
pub struct PurePursuit {
    o: PursuitOptions,
    base: BaseConfig,
    /// The base's outline (`None` for one that is not a polygon: no arc sweep).
    footprint: Option<Footprint>,
    path: Vec<[f64; 2]>,
    progress: usize,
    waited_s: f64,
    backing_s: f64,
}

impl PurePursuit {
    /// A follower with these settings for this base.
    pub fn new(o: PursuitOptions, base: BaseConfig) -> PurePursuit {
        let footprint = Footprint::new(&base.footprint).ok();
        PurePursuit { o, base, footprint, path: Vec::new(), progress: 0, waited_s: 0.0, backing_s: 0.0 }
    }

    /// Whether the footprint, moved along the arc of `(v, w)` for [`SWEEP_S`] (but not
    /// past the goal, `to_goal` m away, as the box), comes within `stop_margin_m` of a
    /// front-laser point it is approaching (nearer than it is now: a wall the base runs
    /// beside does not stop it).
    fn arc_blocked(&self, front: &[[f64; 2]], v: f64, w: f64, to_goal: f64) -> bool {
        let Some(fp) = &self.footprint else { return false };
        let margin = self.o.stop_margin_m;
        let reach = fp.radius_m() + v.abs() * SWEEP_S + margin;
        let steps = (SWEEP_S / SWEEP_STEP_S).round() as usize;
        let poses: Vec<[f64; 3]> = (1..=steps)
            .filter(|&i| v.abs() * i as f64 * SWEEP_STEP_S <= to_goal + GOAL_BOX_MARGIN_M)
            .map(|i| {
                let t = i as f64 * SWEEP_STEP_S;
                let th = w * t;
                if w.abs() < 1e-9 { [v * t, 0.0, 0.0] } else { [v / w * th.sin(), v / w * (1.0 - th.cos()), th] }
            })
            .collect();
        front.iter().filter(|p| p[0].hypot(p[1]) < reach).any(|&p| {
            let now = fp.clearance([0.0; 3], p).distance_m;
            poses.iter().any(|&q| {
                let d = fp.clearance(q, p).distance_m;
                d < margin && d < now - 1e-3
            })
        })
    }

    /// What the front laser sees ahead of the base, `to_goal` metres from the goal:
    /// something in the stopping box, and something in the slowdown zone.
    fn ahead(&self, front: &[[f64; 2]], to_goal: f64) -> (bool, bool) {
        let front_m = self.base.front_m();
        let reach = (to_goal + front_m + GOAL_BOX_MARGIN_M).min(self.o.stop_reach_m);
        let half = self.base.half_width_m() + self.o.stop_margin_m;
        let slow_reach = self.o.slow_zone_ahead_m.min(to_goal + front_m + GOAL_BOX_MARGIN_M);
        let blocked = front.iter().any(|p| p[0] > front_m && p[0] < reach && p[1].abs() < half);
        let near = front.iter().any(|p| p[0] > 0.0 && p[0] < slow_reach && p[1].abs() < self.o.slow_zone_half_width_m);
        (blocked, near)
    }

    /// Nothing within `rear_clear_m` behind the footprint, in its width.
    fn clear_behind(&self, rear: &[[f64; 2]]) -> bool {
        let (back, half) = (self.base.rear_m(), self.base.half_width_m() + self.o.stop_margin_m);
        !rear.iter().any(|p| -p[0] > back && -p[0] < back + self.o.rear_clear_m && p[1].abs() < half)
    }
}

impl Controller for PurePursuit {
    fn set_path(&mut self, path: &[[f64; 2]]) {
        self.path = path.to_vec();
        self.progress = 0;
        self.waited_s = 0.0;
        self.backing_s = 0.0;
    }

    fn compute(&mut self, ctx: &LocalContext) -> Result<Velocity, Stop> {
        let Some(&goal) = self.path.last() else { return Err(Stop::NoPath) };
        let e = ctx.pose;
        let d = |p: [f64; 2]| (p[0] - e[0]).hypot(p[1] - e[1]);
        if d(goal) < ctx.goal_tolerance_m {
            return Err(Stop::GoalReached);
        }
        // Progress: the nearest point a little ahead of the last one.
        let hi = (self.progress + PROGRESS_WINDOW).min(self.path.len());
        if let Some(j) = (self.progress..hi).min_by(|&a, &b| d(self.path[a]).total_cmp(&d(self.path[b]))) {
            self.progress = j;
        }
        let target = self.path[self.progress..].iter().copied().find(|&p| d(p) >= self.o.lookahead_m).unwrap_or(goal);
        let (s, c) = e[2].sin_cos();
        let (dx, dy) = (target[0] - e[0], target[1] - e[1]);
        let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
        let alpha = ly.atan2(lx);
        let (mut v, mut w) = if alpha.abs() > self.o.turn_in_place_rad {
            (0.0, (TURN_GAIN * alpha).clamp(-TURN_MAX_RPS, TURN_MAX_RPS))
        } else {
            let l2 = (lx * lx + ly * ly).max(1e-6);
            let v = self.o.cruise_mps * (1.0 - HEADING_SLOWDOWN * alpha.abs()).max(MIN_SPEED_SHARE);
            let v = v.min(GOAL_APPROACH[0] + GOAL_APPROACH[1] * d(goal));
            (v, v * 2.0 * ly / l2)
        };
        // Small tolerance so that "3 s of 0.1 s steps" is 30 steps, not 31.
        let eps = 1e-9;
        if self.backing_s > eps {
            // Give way to whoever stands in front, if the way back is clear.
            self.backing_s -= ctx.dt;
            return Ok(if self.clear_behind(ctx.rear) {
                Velocity { v_mps: -self.o.backing_mps, w_rps: 0.0 }
            } else {
                Velocity::default()
            });
        }
        if v > 0.0 {
            let (boxed, near) = self.ahead(ctx.front, d(goal));
            if boxed || self.arc_blocked(ctx.front, v, w, d(goal)) {
                self.waited_s += ctx.dt;
                if self.waited_s >= self.o.wait_before_backing_s - eps {
                    self.waited_s = 0.0;
                    self.backing_s = self.o.backing_s;
                }
                return Err(Stop::Obstacle);
            }
            self.waited_s = 0.0;
            let slow = self.o.slow_mps;
            if near && v > slow {
                // As Nav2's collision monitor slows in its slowdown zone.
                (v, w) = (slow, w * slow / v);
            }
        } else {
            self.waited_s = 0.0;
        }
        Ok(Velocity { v_mps: v, w_rps: w })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn follower() -> PurePursuit {
        let mut p = PurePursuit::new(PursuitOptions::default(), BaseConfig::default());
        let path: Vec<[f64; 2]> = (0..=50).map(|i| [i as f64 * 0.2, 0.0]).collect();
        p.set_path(&path);
        p
    }

    fn ctx<'a>(pose: Pose2, front: &'a [[f64; 2]], rear: &'a [[f64; 2]]) -> LocalContext<'a> {
        LocalContext { pose, front, rear, dt: 0.1, goal_tolerance_m: 0.2 }
    }

    /// A person beside the front-left corner, outside the box ahead: a turn towards them
    /// is stopped, a turn away is not (the footprint swept along the command's arc).
    #[test]
    fn a_turn_that_would_swing_into_someone_beside_the_base_stops() {
        // The path bends left: the follower steers left at speed.
        let bend: Vec<[f64; 2]> = (0..=20).map(|i| [0.1 * i as f64, 0.02 * (i * i) as f64]).collect();
        let mut p = PurePursuit::new(PursuitOptions::default(), BaseConfig::default());
        p.set_path(&bend);
        let free = p.compute(&ctx([0.0; 3], &[], &[])).expect("drives");
        assert!(free.v_mps > 0.0 && free.w_rps > 0.2, "{free:?}");
        // A person's front surface 0.1 m left of the 0.3 m half-width, level with the
        // front corner: the box (x past 0.3 m) misses it.
        let person = [[0.25, 0.42], [0.3, 0.45], [0.2, 0.44]];
        assert!(!p.ahead(&person, 2.0).0, "outside the box");
        assert_eq!(p.compute(&ctx([0.0; 3], &person, &[])), Err(Stop::Obstacle));
        // Mirrored to the right, the same turn left swings away from them.
        let right: Vec<[f64; 2]> = person.iter().map(|q| [q[0], -q[1]]).collect();
        let v = p.compute(&ctx([0.0; 3], &right, &[])).expect("turns away");
        assert!(v.v_mps > 0.0, "{v:?}");
    }

    #[test]
    fn on_a_clear_straight_path_it_cruises_and_stops_at_the_end() {
        let mut p = follower();
        let v = p.compute(&ctx([0.0, 0.0, 0.0], &[], &[])).expect("drives");
        assert!((v.v_mps - 1.0).abs() < 1e-12 && v.w_rps.abs() < 1e-12, "{v:?}");
        // Facing away: turns on the spot towards the path.
        let v = p.compute(&ctx([0.0, 0.0, 3.0], &[], &[])).expect("turns");
        assert_eq!(v.v_mps, 0.0);
        assert!(v.w_rps.abs() == TURN_MAX_RPS);
        assert_eq!(p.compute(&ctx([9.9, 0.05, 0.0], &[], &[])), Err(Stop::GoalReached));
        assert_eq!(
            PurePursuit::new(PursuitOptions::default(), BaseConfig::default()).compute(&ctx([0.0; 3], &[], &[])),
            Err(Stop::NoPath)
        );
    }

    #[test]
    fn it_slows_near_people_stops_for_them_and_backs_up_after_waiting() {
        let mut p = follower();
        // Someone 2 m ahead, 0.5 m to the side: the slowdown zone.
        let v = p.compute(&ctx([0.0; 3], &[[2.0, 0.5]], &[])).expect("slow");
        assert!((v.v_mps - 0.35).abs() < 1e-12, "{v:?}");
        // Someone 0.8 m ahead on the centre line: the stopping box, for 3 s (30 steps).
        for _ in 0..30 {
            assert_eq!(p.compute(&ctx([0.0; 3], &[[0.8, 0.0]], &[])), Err(Stop::Obstacle));
        }
        // Then 1 s backing up (10 steps) while the rear is clear, standing when it is not.
        let v = p.compute(&ctx([0.0; 3], &[[0.8, 0.0]], &[])).expect("backs");
        assert!((v.v_mps + 0.2).abs() < 1e-12, "{v:?}");
        let v = p.compute(&ctx([0.0; 3], &[[0.8, 0.0]], &[[-0.5, 0.1]])).expect("waits");
        assert_eq!(v.v_mps, 0.0);
        for _ in 0..8 {
            p.compute(&ctx([0.0; 3], &[[0.8, 0.0]], &[])).expect("backing");
        }
        assert_eq!(p.compute(&ctx([0.0; 3], &[[0.8, 0.0]], &[])), Err(Stop::Obstacle));
        // A wall just past the goal is not an obstacle (a new follower: this one's
        // progress along the path is still at its start).
        let mut p = follower();
        p.compute(&ctx([9.0, 0.0, 0.0], &[], &[])).expect("progress");
        let v = p.compute(&ctx([9.5, 0.0, 0.0], &[[0.9, 0.0]], &[])).expect("goal before a wall");
        assert!(v.v_mps > 0.0);
    }
}
