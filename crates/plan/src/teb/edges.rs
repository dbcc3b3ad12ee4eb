//! The band's cost terms (teb_local_planner's hyper-graph edges), each a scalar residual
//! with its analytic gradient, summed as Σ w·r² (Rösmann et al. 2013, "Efficient
//! trajectory optimization using a sparse model", eq. 5-11).
//!
//! Variables, in band order so that the Hessian is banded (every term touches at most
//! three consecutive poses and two intervals: half-bandwidth [`BANDWIDTH`]):
//! `[ΔT₀ | x₁ y₁ θ₁ ΔT₁ | x₂ y₂ θ₂ ΔT₂ | … | x_{n−2} y_{n−2} θ_{n−2} ΔT_{n−2}]`; the first pose
//! (the robot) and the last (the local goal) are fixed.

use storey_cloud::pose::wrap;

use super::band::Band;
use super::footprint::Footprint;
use super::options::{Kinematics, TebOptions};

/// Half-bandwidth of the Hessian in the variable order above.
pub(crate) const BANDWIDTH: usize = 10;

/// Index of pose `k`'s x among the variables (`None` for the fixed ends).
pub(crate) fn pose_var(k: usize, n: usize) -> Option<usize> {
    (k > 0 && k + 1 < n).then(|| 4 * k - 3)
}

/// Index of interval `i` (between poses `i` and `i + 1`).
pub(crate) fn dt_var(i: usize) -> usize {
    4 * i
}

/// Number of variables of a band of `n ≥ 2` poses.
pub(crate) fn var_count(n: usize) -> usize {
    4 * (n - 2) + 1
}

/// The empty gradient, for sinks that read none.
pub(crate) const NO_GRAD: Grad = Grad { n: 0, e: [(0, 0.0); 16] };

/// A sparse gradient: at most 16 (variable, ∂) entries, repeats allowed.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Grad {
    n: usize,
    e: [(usize, f64); 16],
}

impl Grad {
    fn new() -> Grad {
        Grad { n: 0, e: [(0, 0.0); 16] }
    }
    fn push(&mut self, var: Option<usize>, d: f64) {
        if let Some(v) = var
            && self.n < self.e.len()
        {
            self.e[self.n] = (v, d);
            self.n += 1;
        }
    }
    fn pose(&mut self, base: Option<usize>, d: [f64; 3]) {
        if let Some(b) = base {
            for (j, dj) in d.into_iter().enumerate() {
                self.push(Some(b + j), dj);
            }
        }
    }
    /// `a·self + b·other`.
    fn combine(&self, a: f64, other: &Grad, b: f64) -> Grad {
        let mut g = Grad::new();
        for &(v, d) in &self.e[..self.n] {
            g.push(Some(v), a * d);
        }
        for &(v, d) in &other.e[..other.n] {
            g.push(Some(v), b * d);
        }
        g
    }
    /// `a·self`, in place.
    fn scale(&mut self, a: f64) {
        for e in &mut self.e[..self.n] {
            e.1 *= a;
        }
    }
    pub(crate) fn entries(&self) -> &[(usize, f64)] {
        &self.e[..self.n]
    }
}

/// Where residuals go: the cost alone, or the cost with H = Σ w gᵀg and b = Σ w r g.
pub(crate) trait Sink {
    /// Whether the sink reads gradients (the cost alone does not: its residuals are
    /// given with [`NO_GRAD`] and no gradient is built).
    const GRADIENT: bool = true;
    /// A residual `r` of weight `weight` whose gradient is `scale · g`.
    fn add_scaled(&mut self, weight: f64, r: f64, g: &Grad, scale: f64);
    /// A residual whose gradient is `g`.
    fn add(&mut self, weight: f64, r: f64, g: &Grad) {
        self.add_scaled(weight, r, g, 1.0);
    }
}

/// Sums the cost only.
pub(crate) struct Cost(pub f64);

impl Sink for Cost {
    const GRADIENT: bool = false;
    fn add_scaled(&mut self, weight: f64, r: f64, _: &Grad, _: f64) {
        self.0 += weight * r * r;
    }
}

/// teb's `penaltyBoundToInterval`: how far `x` is outside `[lo + ε, hi − ε]`, and its slope.
fn outside(x: f64, lo: f64, hi: f64, eps: f64) -> (f64, f64) {
    if x < lo + eps {
        (lo + eps - x, -1.0)
    } else if x > hi - eps {
        (x - (hi - eps), 1.0)
    } else {
        (0.0, 0.0)
    }
}

/// teb's `penaltyBoundFromBelow`.
fn below(x: f64, lo: f64, eps: f64) -> (f64, f64) {
    if x < lo + eps { (lo + eps - x, -1.0) } else { (0.0, 0.0) }
}

/// One interval's motion: progress along the chord's mean heading, turn, and the
/// velocities they give over ΔT, each with its gradient (left empty when `grad` is false:
/// the values are the same either way).
struct Segment {
    proj: f64,
    g_proj: Grad,
    turn: f64,
    g_turn: Grad,
    v: f64,
    g_v: Grad,
    w: f64,
    g_w: Grad,
    dx: f64,
    dy: f64,
}

fn segment(band: &Band, i: usize, grad: bool) -> Segment {
    let n = band.len();
    let (a, b, dt) = (band.poses[i], band.poses[i + 1], band.dts[i]);
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let turn = wrap(b[2] - a[2]);
    // The chord of an arc points along the mean of its end headings: progress along it
    // is the arc's length to first order, signed by the direction of travel.
    let m = a[2] + turn / 2.0;
    let (s, c) = m.sin_cos();
    let proj = dx * c + dy * s;
    let (v, w) = (proj / dt, turn / dt);
    let mut seg = Segment { proj, g_proj: NO_GRAD, turn, g_turn: NO_GRAD, v, g_v: NO_GRAD, w, g_w: NO_GRAD, dx, dy };
    if grad {
        let (pa, pb, t) = (pose_var(i, n), pose_var(i + 1, n), Some(dt_var(i)));
        let dm = -dx * s + dy * c;
        seg.g_proj.pose(pa, [-c, -s, 0.5 * dm]);
        seg.g_proj.pose(pb, [c, s, 0.5 * dm]);
        seg.g_turn.pose(pa, [0.0, 0.0, -1.0]);
        seg.g_turn.pose(pb, [0.0, 0.0, 1.0]);
        seg.g_v = seg.g_proj;
        seg.g_v.scale(1.0 / dt);
        seg.g_v.push(t, -v / dt);
        seg.g_w = seg.g_turn;
        seg.g_w.scale(1.0 / dt);
        seg.g_w.push(t, -w / dt);
    }
    seg
}

/// What the band is pushed away from in this outer iteration.
#[derive(Clone, Debug, Default)]
pub(crate) struct Associations {
    /// (pose, static obstacle point).
    pub statics: Vec<(usize, [f64; 2])>,
    /// (pose, predicted centre of a person at that pose's time, person's radius).
    pub dynamics: Vec<(usize, [f64; 2], f64)>,
    /// (pose, via-point).
    pub vias: Vec<(usize, [f64; 2])>,
}

/// Everything the cost needs besides the band.
pub(crate) struct Objective<'a> {
    pub o: &'a TebOptions,
    pub footprint: &'a Footprint,
    pub start_velocity: [f64; 2],
    /// `None`: the band may end moving (teb `free_goal_vel`, for a goal part-way along).
    pub goal_velocity: Option<[f64; 2]>,
    pub reverse: bool,
    pub assoc: &'a Associations,
}

impl Objective<'_> {
    /// Emits every residual of the band into `sink` (the full hyper-graph).
    pub(crate) fn evaluate<S: Sink>(&self, band: &Band, sink: &mut S) {
        let (o, w) = (self.o, &self.o.weights);
        let n = band.len();
        let eps = o.penalty_epsilon;
        let segs: Vec<Segment> = (0..n - 1).map(|i| segment(band, i, S::GRADIENT)).collect();
        // Each heading's (sin, cos) once: the kinematics of the two intervals a pose
        // ends and every obstacle attached to it read them.
        let sc: Vec<(f64, f64)> = band.poses.iter().map(|p| p[2].sin_cos()).collect();
        for (i, s) in segs.iter().enumerate() {
            // Velocity limits, forward and reverse (teb EdgeVelocity).
            let (r, d) = outside(s.v, -o.v_max_reverse_mps, o.v_max_mps, eps);
            sink.add_scaled(w.velocity, r, &s.g_v, d);
            let (r, d) = outside(s.w, -o.w_max_rps, o.w_max_rps, eps);
            sink.add_scaled(w.angular_velocity, r, &s.g_w, d);
            // Time optimality (EdgeTimeOptimal) and shortest path (EdgeShortestPath).
            let mut g = NO_GRAD;
            if S::GRADIENT {
                g.push(Some(dt_var(i)), 1.0);
            }
            sink.add(w.time, band.dts[i], &g);
            if w.shortest_path > 0.0 {
                let l = s.dx.hypot(s.dy).max(1e-9);
                let mut g = NO_GRAD;
                if S::GRADIENT {
                    g.pose(pose_var(i, n), [-s.dx / l, -s.dy / l, 0.0]);
                    g.pose(pose_var(i + 1, n), [s.dx / l, s.dy / l, 0.0]);
                }
                sink.add(w.shortest_path, l, &g);
            }
            self.kinematics(band, &sc, i, s, sink);
        }
        // Accelerations between consecutive intervals, from the start velocity and to the
        // goal velocity (EdgeAcceleration, EdgeAccelerationStart, EdgeAccelerationGoal).
        let acc = |sink: &mut dyn FnMut(f64, f64, &Grad, f64),
                   v1: f64,
                   g1: &Grad,
                   v2: f64,
                   g2: &Grad,
                   span: f64,
                   g_span: &Grad,
                   lim: f64,
                   weight: f64| {
            let a = (v2 - v1) / span;
            let (r, d) = outside(a, -lim, lim, eps);
            if r != 0.0 {
                if S::GRADIENT {
                    let g = g2.combine(1.0 / span, g1, -1.0 / span).combine(1.0, g_span, -a / span);
                    sink(weight, r, &g, d);
                } else {
                    sink(weight, r, &NO_GRAD, d);
                }
            }
        };
        let mut emit = |weight: f64, r: f64, g: &Grad, scale: f64| sink.add_scaled(weight, r, g, scale);
        for i in 0..segs.len().saturating_sub(1) {
            let (s1, s2) = (&segs[i], &segs[i + 1]);
            let span = 0.5 * (band.dts[i] + band.dts[i + 1]);
            let mut g_span = Grad::new();
            g_span.push(Some(dt_var(i)), 0.5);
            g_span.push(Some(dt_var(i + 1)), 0.5);
            acc(&mut emit, s1.v, &s1.g_v, s2.v, &s2.g_v, span, &g_span, o.a_max_mps2, w.acceleration);
            acc(&mut emit, s1.w, &s1.g_w, s2.w, &s2.g_w, span, &g_span, o.alpha_max_rps2, w.angular_acceleration);
        }
        if let (Some(first), Some(last)) = (segs.first(), segs.last()) {
            let none = Grad::new();
            let mut g0 = Grad::new();
            g0.push(Some(dt_var(0)), 1.0);
            let [v0, w0] = self.start_velocity;
            acc(&mut emit, v0, &none, first.v, &first.g_v, band.dts[0], &g0, o.a_max_mps2, w.acceleration);
            acc(&mut emit, w0, &none, first.w, &first.g_w, band.dts[0], &g0, o.alpha_max_rps2, w.angular_acceleration);
            if let Some([vg, wg]) = self.goal_velocity {
                let mut gl = Grad::new();
                gl.push(Some(dt_var(n - 2)), 1.0);
                acc(&mut emit, last.v, &last.g_v, vg, &none, band.dts[n - 2], &gl, o.a_max_mps2, w.acceleration);
                acc(
                    &mut emit,
                    last.w,
                    &last.g_w,
                    wg,
                    &none,
                    band.dts[n - 2],
                    &gl,
                    o.alpha_max_rps2,
                    w.angular_acceleration,
                );
            }
        }
        self.obstacles(band, &sc, sink);
    }

    /// Non-holonomic kinematics, the preferred direction and the turning radius
    /// (EdgeKinematicsDiffDrive / EdgeKinematicsCarlike).
    fn kinematics<S: Sink>(&self, band: &Band, sc: &[(f64, f64)], i: usize, s: &Segment, sink: &mut S) {
        let (o, w) = (self.o, &self.o.weights);
        let n = band.len();
        let (pa, pb) = (pose_var(i, n), pose_var(i + 1, n));
        let (sa, ca) = sc[i];
        let (sb, cb) = sc[i + 1];
        // Both headings make the same angle with the chord (an arc): eq. (7) of Rösmann 2012.
        let r = (ca + cb) * s.dy - (sa + sb) * s.dx;
        let mut g = NO_GRAD;
        if S::GRADIENT {
            g.pose(pa, [sa + sb, -(ca + cb), -sa * s.dy - ca * s.dx]);
            g.pose(pb, [-(sa + sb), ca + cb, -sb * s.dy - cb * s.dx]);
        }
        sink.add(w.nonholonomic, r, &g);
        // Forward (or, asked to reverse, backward) driving.
        let (x, sign) = if self.reverse { (-s.proj, -1.0) } else { (s.proj, 1.0) };
        let (r, d) = below(x, 0.0, 0.0);
        sink.add_scaled(w.direction, r, &s.g_proj, d * sign);
        if let Kinematics::CarLike { min_turning_radius_m: rmin } = o.kinematics
            && rmin > 0.0
        {
            // |progress| ≥ r_min·|turn|: no tighter than the turning circle.
            let x = s.proj.abs() - rmin * s.turn.abs();
            let (r, d) = below(x, 0.0, 0.0);
            if r != 0.0 {
                let g_x = if S::GRADIENT {
                    s.g_proj.combine(s.proj.signum(), &s.g_turn, -rmin * s.turn.signum())
                } else {
                    NO_GRAD
                };
                sink.add_scaled(w.turning_radius, r, &g_x, d);
            }
        }
    }

    /// Static obstacles, people at the band's times, via-points (EdgeObstacle,
    /// EdgeInflatedObstacle, EdgeDynamicObstacle, EdgeViaPoint).
    fn obstacles<S: Sink>(&self, band: &Band, sc: &[(f64, f64)], sink: &mut S) {
        let (o, w) = (self.o, &self.o.weights);
        let n = band.len();
        let eps = o.penalty_epsilon;
        let mut clearance = |k: usize, c: [f64; 2], radius: f64, min: f64, infl: f64, w_min: f64, w_infl: f64| {
            let Some(pv) = pose_var(k, n) else { return };
            // Both penalties are zero when even the circumradius bound keeps the point
            // past the larger of their thresholds: the polygon need not be measured.
            let pose = band.poses[k];
            let reach = self.footprint.radius_m() + radius + (min + eps).max(infl) + 1e-9;
            let (dx, dy) = (c[0] - pose[0], c[1] - pose[1]);
            if dx * dx + dy * dy >= reach * reach {
                return;
            }
            let q = self.footprint.clearance_rotated(pose, sc[k], c);
            let d = q.distance_m - radius;
            let mut g = NO_GRAD;
            for (r, slope, weight) in [
                {
                    let (r, s) = below(d, min, eps);
                    (r, s, w_min)
                },
                {
                    let (r, s) = below(d, infl, 0.0);
                    (r, s, w_infl)
                },
            ] {
                if r > 0.0 {
                    if S::GRADIENT {
                        g.n = 0;
                        g.pose(Some(pv), q.gradient.map(|x| slope * x));
                    }
                    sink.add(weight, r, &g);
                }
            }
        };
        for &(k, p) in &self.assoc.statics {
            clearance(k, p, 0.0, o.min_obstacle_dist_m, o.inflation_dist_m, w.obstacle, w.inflation);
        }
        for &(k, p, radius) in &self.assoc.dynamics {
            clearance(k, p, radius, o.min_dynamic_dist_m, o.dynamic_inflation_dist_m, w.dynamic, w.dynamic_inflation);
        }
        for &(k, v) in &self.assoc.vias {
            let Some(pv) = pose_var(k, n) else { continue };
            let p = band.poses[k];
            for j in 0..2 {
                let mut g = NO_GRAD;
                if S::GRADIENT {
                    g.push(Some(pv + j), 1.0);
                }
                sink.add(w.via, p[j] - v[j], &g);
            }
        }
    }
}
