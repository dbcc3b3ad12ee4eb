//! Algorithm 1 of the seed paper (Online TEB local planner): initialise or update the
//! band, `I_teb` outer iterations each resizing it, re-associating obstacles and calling
//! the optimiser, replanning from the global route when the band grew too long, checking
//! the first poses against the footprint, and returning the first (v, ω).

use storey_cloud::pose::wrap;

use super::band::{Band, Pose};
use super::edges::{Associations, Objective};
use super::footprint::Footprint;
use super::homotopy::{explore, polyline_m, same_class, signature};
use super::options::TebOptions;
use super::points::PointGrid;
use super::solve::{SolveReport, optimize};
use crate::error::Result;

/// A person (or any moving obstacle): a disc moving at constant velocity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DynamicObstacle {
    /// Centre now (map frame, m).
    pub position: [f64; 2],
    /// Velocity (m/s).
    pub velocity: [f64; 2],
    /// Radius (m).
    pub radius_m: f64,
}

/// One cycle's input.
#[derive(Clone, Copy, Debug)]
pub struct TebProblem<'a> {
    /// The robot's pose (map frame of its floor).
    pub start: Pose,
    /// Its velocity now (v m/s, ω rad/s).
    pub velocity: [f64; 2],
    /// The global route ahead (map frame); its last point is the goal.
    pub path: &'a [[f64; 2]],
    /// Heading wanted at the route's last point (rad); `None`: along the last segment.
    pub goal_heading: Option<f64>,
    /// Drive backwards (leaving an elevator car, Fig. 15 f-h).
    pub reverse: bool,
    /// Static obstacle points (map frame, m).
    pub obstacles: &'a [[f64; 2]],
    /// People, with their velocities.
    pub people: &'a [DynamicObstacle],
}

/// Why the band gives no command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TebStop {
    /// No route, or a route or pose that is not finite.
    NoPath,
    /// The band's first poses meet an obstacle (Algorithm 1, line 9), or the base, braked
    /// at its limits from the band's command, would: the base waits.
    Blocked,
    /// The optimiser returned no finite band.
    Infeasible,
}

/// One cycle's output: the command and what it took.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TebCommand {
    /// Forward speed (m/s).
    pub v_mps: f64,
    /// Turn rate (rad/s).
    pub w_rps: f64,
    /// The band was rebuilt from the global route this cycle (Algorithm 1, line 8).
    pub replanned: bool,
    /// The optimiser's cost before and after, and its accepted steps, summed over the
    /// outer iterations.
    pub report: SolveReport,
}

/// The timed-elastic-band planner, warm-started from cycle to cycle, with up to
/// `max_classes` candidate bands in distinctive topologies (the route's and those of the
/// paths round the obstacles that block it, told apart by H-signature); the cheapest
/// feasible one drives.
#[derive(Clone, Debug)]
pub struct Teb {
    o: TebOptions,
    footprint: Footprint,
    candidates: Vec<Candidate>,
    reverse: bool,
}

#[derive(Clone, Debug)]
struct Candidate {
    band: Band,
    lambda: f64,
    /// Seeded from the route itself (the band Algorithm 1 replans).
    route: bool,
    cost: f64,
}

/// Initial Levenberg-Marquardt damping of a new band.
const LAMBDA_0: f64 = 1e-3;
/// A candidate replaces the one driving only when this much cheaper (teb
/// `selection_cost_hysteresis` 1.0; a little hysteresis stops flip-flopping).
const SWITCH_SHARE: f64 = 0.9;
/// A candidate costing more than this many times the driving one is dropped.
const DROP_RATIO: f64 = 3.0;
/// An obstacle already inside the footprint may come this much closer along the band
/// before it blocks (m): the sweep's own interpolation error.
const CONTACT_SLACK_M: f64 = 0.01;
/// How far past the lookahead the local goal may be moved to clear an obstacle (m).
const GOAL_SHIFT_M: f64 = 2.0;
/// Extra clearance of a detour's initial path beyond the least obstacle distance (m).
const DETOUR_MARGIN_M: f64 = 0.15;

impl Teb {
    /// A planner with these (validated) settings for this footprint.
    pub fn new(o: TebOptions, footprint: Footprint) -> Result<Teb> {
        o.validate()?;
        Ok(Teb { o, footprint, candidates: Vec::new(), reverse: false })
    }

    /// The band that drove in the last cycle (empty before the first, and after a stop).
    pub fn band(&self) -> &Band {
        static EMPTY: Band = Band { poses: Vec::new(), dts: Vec::new() };
        self.candidates.first().map_or(&EMPTY, |c| &c.band)
    }

    /// Every candidate band of the last cycle, the driving one first.
    pub fn bands(&self) -> impl Iterator<Item = &Band> {
        self.candidates.iter().map(|c| &c.band)
    }

    /// The settings.
    pub fn options(&self) -> &TebOptions {
        &self.o
    }

    /// The footprint.
    pub fn footprint(&self) -> &Footprint {
        &self.footprint
    }

    /// Forgets the bands: the next cycle starts new ones.
    pub fn reset(&mut self) {
        self.candidates.clear();
    }

    /// One control cycle (Algorithm 1).
    pub fn plan(&mut self, p: &TebProblem) -> std::result::Result<TebCommand, TebStop> {
        let finite =
            p.start.iter().chain(&p.velocity).all(|v| v.is_finite()) && p.path.iter().flatten().all(|v| v.is_finite());
        if p.path.is_empty() || !finite {
            self.reset();
            return Err(TebStop::NoPath);
        }
        let grid = PointGrid::new(p.obstacles);
        let Some((local, goal, at_end)) = self.local_goal(p, &grid) else {
            self.reset();
            return Err(TebStop::Blocked);
        };
        // Line 2: update the bands of the last cycle, or initialise.
        if self.reverse != p.reverse {
            self.reset();
            self.reverse = p.reverse;
        }
        let (reinit, min_poses) = (self.o.reinit_goal_m, self.o.min_poses);
        self.candidates
            .retain(|c| c.band.poses.last().is_some_and(|g| (g[0] - goal[0]).hypot(g[1] - goal[1]) <= reinit));
        for c in &mut self.candidates {
            c.band.prune_to(p.start, c.band.len(), min_poses);
            if let Some(g) = c.band.poses.last_mut() {
                *g = goal;
            }
        }
        // Homotopy classes: one band per class. Bands of last cycle now in the same class
        // as an earlier one (the one driving first) are dropped; then the route and the
        // paths round the blockers seed bands for classes not yet held.
        let clear = self.footprint.half_width_m() + self.o.min_obstacle_dist_m + DETOUR_MARGIN_M;
        let v = if p.reverse { self.o.v_max_reverse_mps } else { self.o.v_max_mps };
        let fit = self.footprint.half_width_m();
        let found = explore(p.start, &local, &grid, p.people, clear, fit, v.max(1e-3));
        let origin = [p.start[0], p.start[1]];
        let mut classes: Vec<Vec<f64>> = Vec::new();
        let mut route_kept = false;
        let mut first = true;
        self.candidates.retain(|c| {
            let driving = std::mem::take(&mut first);
            let h = signature(origin, &timed(&c.band), &found.obstacles);
            let held = classes.iter().any(|g| same_class(g, &h));
            if c.route && !route_kept {
                // The band from the route is always kept: a fresh way out of a poor
                // optimum (a loop round something no longer in the way has the route's
                // class once nothing blocks it). The route runs through what blocks it,
                // so its band holds its class only when driving: a path round the blocker
                // seeds a band of that class beside it.
                route_kept = true;
                if driving && !held {
                    classes.push(h);
                }
                return true;
            }
            if !held {
                classes.push(h);
            }
            !held
        });
        if !route_kept {
            let band = self.initial(p, &local, goal);
            self.candidates.push(Candidate { band, lambda: LAMBDA_0, route: true, cost: f64::INFINITY });
        }
        for (path, h) in &found.paths {
            if self.candidates.len() >= self.o.max_classes {
                break;
            }
            if classes.iter().any(|g| same_class(g, h)) {
                continue;
            }
            classes.push(h.clone());
            let band = self.initial(p, path, goal);
            self.candidates.push(Candidate { band, lambda: LAMBDA_0, route: false, cost: f64::INFINITY });
        }
        let reference_m = polyline_m(origin, &local);
        let mut replanned = false;
        let mut report = SolveReport::default();
        for i in 0..self.candidates.len() {
            let mut r = self.iterate(i, p, &grid, &local, at_end);
            // Lines 7-8: a band much longer than the route (a detour round many people)
            // is rebuilt from the route and optimised again.
            if self.candidates[i].route
                && self.candidates[i].band.length_m() > self.o.replan_factor * reference_m + self.o.replan_margin_m
            {
                self.candidates[i].band = self.initial(p, &local, goal);
                self.candidates[i].lambda = LAMBDA_0;
                r = self.iterate(i, p, &grid, &local, at_end);
                replanned = true;
            }
            if i == 0 {
                report = r;
            }
        }
        // Line 9: drop bands that are not finite or meet an obstacle in their first
        // poses. Of the rest, those whose whole sweep is clear come first (a band may hop
        // over an obstacle between two poses), then the cheapest; the one driving keeps
        // its place unless another is clearly better.
        let any_finite = self.candidates.iter().any(|c| c.cost.is_finite());
        let mut rank: Vec<(bool, f64)> = Vec::new();
        let mut keep = Vec::new();
        for c in &self.candidates {
            let ok = c.band.poses.iter().flatten().chain(&c.band.dts).all(|v| v.is_finite())
                && self.feasible(&c.band, p, &grid, self.o.feasibility_poses);
            keep.push(ok);
            if ok {
                rank.push((!self.feasible(&c.band, p, &grid, usize::MAX), c.cost));
            }
        }
        let mut keep = keep.into_iter();
        self.candidates.retain(|_| keep.next().unwrap_or(false));
        if self.candidates.is_empty() {
            return Err(if any_finite { TebStop::Blocked } else { TebStop::Infeasible });
        }
        let best = (0..rank.len())
            .min_by(|&a, &b| rank[a].0.cmp(&rank[b].0).then(rank[a].1.total_cmp(&rank[b].1)))
            .unwrap_or(0);
        if best != 0 && ((!rank[best].0 && rank[0].0) || rank[best].1 < SWITCH_SHARE * rank[0].1) {
            self.candidates.swap(0, best);
            report = SolveReport::default();
        }
        // Candidates far costlier than the one driving are dropped (seeded afresh when
        // still wanted) rather than optimised on as they grow.
        let c0 = self.candidates[0].cost;
        let mut first = true;
        self.candidates.retain(|c| std::mem::take(&mut first) || c.cost <= DROP_RATIO * c0);
        // Line 10: the first control input.
        let band = &self.candidates[0].band;
        let (a, b, dt) = (band.poses[0], band.poses[1], band.dts[0]);
        let turn = wrap(b[2] - a[2]);
        let m = a[2] + turn / 2.0;
        let v = ((b[0] - a[0]) * m.cos() + (b[1] - a[1]) * m.sin()) / dt;
        let w = turn / dt;
        let (v, w) =
            (v.clamp(-self.o.v_max_reverse_mps, self.o.v_max_mps), w.clamp(-self.o.w_max_rps, self.o.w_max_rps));
        if !self.stops_clear(p, &grid, [v, w]) {
            return Err(TebStop::Blocked);
        }
        Ok(TebCommand { v_mps: v, w_rps: w, replanned, report })
    }

    /// Whether the base, given `cmd` for one `control_period_s` and then braked at its
    /// acceleration limits, stops with its footprint clear of every static point (one
    /// already overlapped may not be gone deeper into).
    fn stops_clear(&self, p: &TebProblem, grid: &PointGrid, cmd: [f64; 2]) -> bool {
        const STEP_S: f64 = 0.05;
        let (a, alpha) = (self.o.a_max_mps2 * STEP_S, self.o.alpha_max_rps2 * STEP_S);
        let (mut pose, mut vel) = (p.start, p.velocity);
        let mut t = 0.0;
        // Braking from the top speed takes v_max / a_max; a bound on the steps for any
        // finite input.
        let most = ((self.o.control_period_s
            + (self.o.v_max_mps.max(self.o.v_max_reverse_mps) + vel[0].abs()) / self.o.a_max_mps2
            + (self.o.w_max_rps + vel[1].abs()) / self.o.alpha_max_rps2)
            / STEP_S)
            .ceil()
            .min(1e4) as usize
            + 1;
        for _ in 0..most {
            let target = if t < self.o.control_period_s { cmd } else { [0.0, 0.0] };
            vel = [vel[0] + (target[0] - vel[0]).clamp(-a, a), vel[1] + (target[1] - vel[1]).clamp(-alpha, alpha)];
            let m = pose[2] + vel[1] * STEP_S / 2.0;
            pose =
                [pose[0] + vel[0] * STEP_S * m.cos(), pose[1] + vel[0] * STEP_S * m.sin(), pose[2] + vel[1] * STEP_S];
            t += STEP_S;
            if self.touches_static(grid, p.start, pose) {
                return false;
            }
            if t >= self.o.control_period_s && vel[0] == 0.0 && vel[1] == 0.0 {
                break;
            }
        }
        true
    }

    /// Whether the footprint at `pose` overlaps a static point it did not already overlap
    /// at `start` by as much ([`CONTACT_SLACK_M`]): something the base is already in
    /// (a person who walked into a corner) only blocks motion that goes deeper into it.
    fn touches_static(&self, grid: &PointGrid, start: Pose, pose: Pose) -> bool {
        let reach = self.footprint.radius_m() + 0.01;
        let sc = pose[2].sin_cos();
        grid.near([pose[0], pose[1]], reach).any(|o| {
            let (dx, dy) = (o[0] - pose[0], o[1] - pose[1]);
            // Beyond the circumradius nothing is inside.
            if dx * dx + dy * dy >= reach * reach {
                return false;
            }
            let d = self.footprint.clearance_rotated(pose, sc, o).distance_m;
            d < 0.0 && d < allowed(self.footprint.clearance(start, o).distance_m)
        })
    }

    /// The route's points from the one nearest the robot up to `lookahead_m` along it,
    /// the local goal pose at their end, and whether the band stops there (the route's
    /// end, or a goal held back before an obstacle).
    /// The local goal is moved on along the route past an obstacle that covers it (up to
    /// [`GOAL_SHIFT_M`] further), else back before it: a goal the footprint cannot stand
    /// on makes every band end in a collision. `None` when the goal touches something and
    /// no point between the robot and it stands clear.
    fn local_goal(&self, p: &TebProblem, grid: &PointGrid) -> Option<(Vec<[f64; 2]>, Pose, bool)> {
        let d2 = |q: &[f64; 2]| (q[0] - p.start[0]).powi(2) + (q[1] - p.start[1]).powi(2);
        let near = (0..p.path.len()).min_by(|&a, &b| d2(&p.path[a]).total_cmp(&d2(&p.path[b]))).unwrap_or(0);
        let mut end = near;
        let mut along = d2(&p.path[near]).sqrt();
        while end + 1 < p.path.len() {
            let (a, b) = (p.path[end], p.path[end + 1]);
            along += (b[0] - a[0]).hypot(b[1] - a[1]);
            if along > self.o.lookahead_m {
                break;
            }
            end += 1;
        }
        let heading_at = |i: usize| {
            let (a, b) = if i + 1 < p.path.len() {
                (p.path[i], p.path[i + 1])
            } else if i > 0 {
                (p.path[i - 1], p.path[i])
            } else {
                return p.start[2];
            };
            (b[1] - a[1]).atan2(b[0] - a[0])
        };
        // The footprint on route point `i` facing `heading` keeps `margin` from every
        // static point and stays off every person.
        let fits = |i: usize, heading: f64, margin: f64| {
            let pose = [p.path[i][0], p.path[i][1], heading];
            grid.near(p.path[i], self.footprint.radius_m() + margin)
                .all(|o| self.footprint.clearance(pose, o).distance_m >= margin)
                && p.people.iter().all(|q| self.footprint.clearance(pose, q.position).distance_m >= q.radius_m)
        };
        let clear = |i: usize| fits(i, heading_at(i), self.o.min_obstacle_dist_m);
        // The goal moved back before an obstacle is where the band stops (as at the
        // route's end), not a point it passes through at speed.
        let mut held = false;
        if !clear(end) {
            let mut ahead = end;
            let mut extra = 0.0;
            while ahead + 1 < p.path.len() && extra < GOAL_SHIFT_M && !clear(ahead) {
                extra += (p.path[ahead + 1][0] - p.path[ahead][0]).hypot(p.path[ahead + 1][1] - p.path[ahead][1]);
                ahead += 1;
            }
            if clear(ahead) {
                end = ahead;
            } else if let Some(back) = (near + 1..end).rev().find(|&i| clear(i)) {
                end = back;
                held = true;
            }
        }
        // A goal where the footprint itself would touch something (a person standing at
        // the route's end, not only nearer than `min_obstacle_dist_m`) ends the band at the
        // last point before it where the footprint stands clear; with none left between
        // the robot and it, there is no goal to drive to: the way is blocked.
        let flip = if p.reverse { std::f64::consts::PI } else { 0.0 };
        let touches = |i: usize| !fits(i, wrap(heading_at(i) + flip), 0.0);
        if touches(end) {
            end = (near + 1..end).rev().find(|&i| !touches(i))?;
            held = true;
        }
        let local: Vec<[f64; 2]> = p.path[near..=end].to_vec();
        let at_end = end + 1 == p.path.len();
        let g = p.path[end];
        let along_route = if end > 0 {
            let a = p.path[end - 1];
            Some((g[1] - a[1]).atan2(g[0] - a[0]))
        } else if end + 1 < p.path.len() {
            let b = p.path[end + 1];
            Some((b[1] - g[1]).atan2(b[0] - g[0]))
        } else {
            None
        };
        let heading = match (at_end, p.goal_heading, along_route) {
            (true, Some(h), _) => h,
            (_, _, Some(h)) => wrap(h + flip),
            _ => {
                // A one-point route: face it from here.
                let h = (g[1] - p.start[1]).atan2(g[0] - p.start[0]);
                if (g[0] - p.start[0]).hypot(g[1] - p.start[1]) > 1e-6 { wrap(h + flip) } else { p.start[2] }
            }
        };
        Some((local, [g[0], g[1], heading], at_end || held))
    }

    /// A new band from the robot along `local` (its last point the local goal) to `goal`.
    fn initial(&self, p: &TebProblem, local: &[[f64; 2]], goal: Pose) -> Band {
        let way = local.get(..local.len().saturating_sub(1)).unwrap_or(&[]);
        let v = if p.reverse { self.o.v_max_reverse_mps.max(1e-3) } else { self.o.v_max_mps };
        Band::along(p.start, way, goal, v * self.o.dt_ref_s, [v, self.o.w_max_rps], p.reverse, self.o.min_poses)
    }

    /// Lines 3-6: resize, associate, optimise, `I_teb` times.
    fn iterate(&mut self, i: usize, p: &TebProblem, grid: &PointGrid, local: &[[f64; 2]], at_end: bool) -> SolveReport {
        let mut total = SolveReport::default();
        let mut c = std::mem::replace(
            &mut self.candidates[i],
            Candidate { band: Band::default(), lambda: LAMBDA_0, route: false, cost: 0.0 },
        );
        let outers = if i == 0 { self.o.outer_iterations } else { self.o.alternative_outer_iterations };
        for outer in 0..outers {
            c.band.resize(self.o.dt_ref_s, self.o.dt_hysteresis_s, self.o.min_poses, self.o.max_poses);
            let assoc = self.associate(&c.band, p, grid, local);
            let obj = Objective {
                o: &self.o,
                footprint: &self.footprint,
                start_velocity: p.velocity,
                goal_velocity: at_end.then_some([0.0, 0.0]),
                reverse: p.reverse,
                assoc: &assoc,
            };
            let r = optimize(&mut c.band, &obj, self.o.inner_iterations, &mut c.lambda);
            if outer == 0 {
                total.cost[0] = r.cost[0];
            }
            total.cost[1] = r.cost[1];
            total.steps += r.steps;
        }
        c.cost = total.cost[1];
        self.candidates[i] = c;
        total
    }

    /// Line 5: obstacles for each pose (teb's association: everything nearer than
    /// `obstacle_force_m`, plus the nearest on each side within `obstacle_cutoff_m`),
    /// people at the pose's time, and via-points along the route to their nearest pose.
    fn associate(&self, band: &Band, p: &TebProblem, grid: &PointGrid, local: &[[f64; 2]]) -> Associations {
        let mut a = Associations::default();
        let n = band.len();
        let reach = self.o.obstacle_cutoff_m + self.footprint.radius_m();
        let times = band.times();
        let radius = self.footprint.radius_m();
        // A point's clearance lies between its distance from the pose less the
        // circumradius and (origin inside) less the inradius: a side's nearest unforced
        // point is no farther than the least upper bound of the points that cannot be
        // forced, and points whose lower bound exceeds it (by more than rounding) are
        // skipped before the polygon is measured: the same choice, fewer polygons.
        let inradius = self.footprint.inradius_m();
        let mut near: Vec<([f64; 2], f64, bool)> = Vec::new();
        for (k, (&pose, &t)) in band.poses.iter().zip(&times).enumerate().take(n.saturating_sub(1)).skip(1) {
            let (mut left, mut right) = ((f64::INFINITY, None), (f64::INFINITY, None));
            let (s, c) = pose[2].sin_cos();
            near.clear();
            let mut bound = [f64::INFINITY; 2];
            for o in grid.near([pose[0], pose[1]], reach) {
                let (dx, dy) = (o[0] - pose[0], o[1] - pose[1]);
                if dx.abs() > reach || dy.abs() > reach || dx * dx + dy * dy > reach * reach {
                    continue;
                }
                let is_left = -s * dx + c * dy >= 0.0;
                let dist = (dx * dx + dy * dy).sqrt();
                // Only points that cannot be forced in bound the side's nearest (a forced
                // point is not a candidate for it).
                if let Some(r_in) = inradius.filter(|_| dist - radius >= self.o.obstacle_force_m) {
                    let b = &mut bound[usize::from(is_left)];
                    *b = b.min(dist - r_in);
                }
                near.push((o, dist, is_left));
            }
            for &(o, dist, is_left) in &near {
                // The clearance is at least the centre distance less the circumradius: a
                // point that can neither be forced in nor beat its side's nearest is skipped
                // before the polygon is measured.
                let floor = dist - radius;
                let best = if is_left { left.0 } else { right.0 };
                if floor >= self.o.obstacle_force_m && (floor >= best || floor > bound[usize::from(is_left)] + 1e-9) {
                    continue;
                }
                let d = self.footprint.clearance_rotated(pose, (s, c), o).distance_m;
                if d > self.o.obstacle_cutoff_m {
                    continue;
                }
                if d < self.o.obstacle_force_m {
                    a.statics.push((k, o));
                } else if is_left {
                    if d < left.0 {
                        left = (d, Some(o));
                    }
                } else if d < right.0 {
                    right = (d, Some(o));
                }
            }
            a.statics.extend([left.1, right.1].into_iter().flatten().map(|o| (k, o)));
            for person in p.people {
                let c = [person.position[0] + person.velocity[0] * t, person.position[1] + person.velocity[1] * t];
                if self.footprint.clearance(pose, c).distance_m - person.radius_m < self.o.obstacle_cutoff_m {
                    a.dynamics.push((k, c, person.radius_m));
                }
            }
        }
        if self.o.via_spacing_m > 0.0 && n > 2 {
            let mut since = 0.0;
            for w in local.windows(2) {
                since += (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
                if since >= self.o.via_spacing_m {
                    since = 0.0;
                    let v = w[1];
                    let d2 = |k: usize| (band.poses[k][0] - v[0]).powi(2) + (band.poses[k][1] - v[1]).powi(2);
                    if let Some(k) = (1..n - 1).min_by(|&x, &y| d2(x).total_cmp(&d2(y))) {
                        a.vias.push((k, v));
                    }
                }
            }
        }
        a
    }

    /// Line 9: the footprint along the first `upto` poses (interpolated every 5 cm and
    /// 5°) touches no static point, nor, within the first `feasibility_poses`, a person
    /// at that pose's time.
    fn feasible(&self, band: &Band, p: &TebProblem, grid: &PointGrid, upto: usize) -> bool {
        let times = band.times();
        let last = upto.min(band.len() - 1);
        let people_upto = self.o.feasibility_poses;
        // Something the footprint already overlaps (a person who walked into a corner)
        // only blocks motion that goes deeper into it: the base may back away.
        let start = band.poses[0];
        let hits = |pose: Pose, t: f64, k: usize| {
            self.touches_static(grid, start, pose)
                || k <= people_upto
                    && p.people.iter().any(|q| {
                        let c = [q.position[0] + q.velocity[0] * t, q.position[1] + q.velocity[1] * t];
                        let d0 = self.footprint.clearance(start, q.position).distance_m - q.radius_m;
                        self.footprint.clearance(pose, c).distance_m - q.radius_m < allowed(d0)
                    })
        };
        for k in 1..=last {
            let (a, b) = (band.poses[k - 1], band.poses[k]);
            let turn = wrap(b[2] - a[2]);
            let steps = (((b[0] - a[0]).hypot(b[1] - a[1]) / 0.05).max(turn.abs() / 5f64.to_radians())).ceil().max(1.0)
                as usize;
            for j in 1..=steps {
                let f = j as f64 / steps as f64;
                let q = [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * turn];
                if hits(q, times[k - 1] + f * band.dts[k - 1], k) {
                    return false;
                }
            }
        }
        true
    }
}

/// A band's poses after the first, with their times: the path its H-signature is taken
/// along.
fn timed(band: &Band) -> Vec<([f64; 2], f64)> {
    band.poses.iter().zip(band.times()).skip(1).map(|(q, t)| ([q[0], q[1]], t)).collect()
}

/// How far into the footprint a point may come (m, negative inside) given how far in it
/// was at the start (`d0`): a point outside may not enter, one inside may not go more
/// than [`CONTACT_SLACK_M`] deeper.
fn allowed(d0: f64) -> f64 {
    if d0 < 0.0 { d0 - CONTACT_SLACK_M } else { 0.0 }
}
